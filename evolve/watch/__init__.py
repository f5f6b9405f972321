"""Observers of one run (:class:`evolve.core.run.Observer`) and what they leave behind.

- :mod:`evolve.watch.observers` -- the progress bar (stderr) and the per-generation lines;
- :mod:`evolve.watch.checkpoint` -- the run folder's ``checkpoint``, ``best.pt`` and
  ``history.csv``, written each generation, and reading a checkpoint back to resume;
- :mod:`evolve.watch.plotting` -- the matplotlib set-up every figure shares and a run's
  ``convergence.png``;
- :mod:`evolve.watch.report` -- the end of a run: final files, the held-out comparison
  with Strombom and the video.

Imports only :mod:`evolve.core`.
"""
