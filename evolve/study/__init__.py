"""What the project measures with many runs: the paper's experiments and their reading.

- :mod:`evolve.study.jobs` -- a resumable store of pure jobs (one file per finished job);
- :mod:`evolve.study.sweep` -- the sweep: GA and evaluation jobs per noise level, its
  output folder and files;
- :mod:`evolve.study.summary`, :mod:`evolve.study.stats` -- its tables and claim tests;
- :mod:`evolve.study.figures` -- its figures;
- :mod:`evolve.study.sensitivity` -- the claims' verdicts under each reading of the noise;
- :mod:`evolve.study.obstacle_report` -- the obstacle study's table and figure;
- :mod:`evolve.study.remeasure` -- the shipped networks on seeds no study used;
- :mod:`evolve.study.bench` -- the speed of evolution.

Imports only :mod:`evolve.core` and :mod:`evolve.watch`; the command lines that run these
are in :mod:`evolve.cli`.
"""
