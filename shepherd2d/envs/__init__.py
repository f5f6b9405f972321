"""The environments: Gymnasium's single and vector envs and PettingZoo's parallel env.

- :mod:`.core`: what the three share over the world (the scenario from keyword
  arguments, episode seeds, the step's outcome, the action checks, ``ResetNeeded``,
  the spaces, rendering);
- :mod:`.single`: :class:`~shepherd2d.ShepherdEnv`, one dog, one episode at a time;
- :mod:`.vector`: :class:`~shepherd2d.ShepherdVectorEnv`, K episodes in one batched world;
- :mod:`.parallel`: :class:`~shepherd2d.ShepherdParallelEnv` / ``parallel_env``, M dogs.

The public names are the package root's (``shepherd2d.ShepherdEnv``); ``Shepherd2D-v0``
is registered by :func:`shepherd2d.register_env`.  Importing this sub-package loads
nothing: each module loads Gymnasium (and the parallel env PettingZoo) itself.
"""
