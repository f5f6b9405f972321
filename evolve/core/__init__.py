"""The evolution itself, in reading order: settings, problem, searcher, backends, loop.

- :mod:`evolve.core.config` -- every setting (GA, run, sweep), validated, named once;
- :mod:`evolve.core.problem` -- the *problem* (:class:`~evolve.core.problem.ShepherdProblem`):
  what a fitness evaluation is -- genomes decoded into networks, scored by batched
  shepherding episodes (Eq. 14);
- :mod:`evolve.core.ga` -- the *searcher* (:class:`~evolve.core.ga.GeneticAlgorithm`):
  ask/tell on seed-chain genomes, knowing nothing of networks;
- :mod:`evolve.core.backends` -- where the problem's work runs (in-process, a process
  pool, Ray);
- :mod:`evolve.core.run` -- the loop (:class:`~evolve.core.run.Evolution`), its state and
  the :class:`~evolve.core.run.Observer` hooks.

The core writes and prints nothing and imports nothing from the other rooms
(:mod:`evolve.watch`, :mod:`evolve.study`, :mod:`evolve.cli`).
"""
