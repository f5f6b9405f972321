"""The command lines of the evolution, one module per command.

Shared helpers (options made from config fields, output folders, stops, the help
formatter) are in :mod:`evolve.cli.common`.  Every command module offers
``build_parser() -> argparse.ArgumentParser`` and ``main(argv=None) -> int``; each has a
console script and a ``python -m`` form:

- :mod:`evolve.cli.evolve` -- ``evolve`` (``python -m evolve``): one GA run;
- :mod:`evolve.cli.sweep` -- ``evolve-sweep`` (``python -m evolve.sweep``): the paper's
  experiments, and with ``--sensitivity`` the sensitivity study;
- :mod:`evolve.cli.sensitivity` -- ``evolve-sensitivity`` (``python -m
  evolve.sensitivity``): the claims' verdicts of finished sweeps;
- :mod:`evolve.cli.remeasure` -- ``evolve-remeasure`` (``python -m evolve.remeasure``):
  the shipped networks on new seeds;
- :mod:`evolve.cli.obstacle_report` -- ``evolve-obstacles`` (``python -m
  evolve.obstacle_report``): the obstacle study's table and figure;
- :mod:`evolve.cli.bench` -- ``evolve-bench`` (``python -m evolve.bench``): the speed of
  evolution.
"""

from shepherd2d.firstrun import announce

announce()  # before a command's heavy imports: a first run says it compiles, at once
