"""A batched Gymnasium ``VectorEnv``: K shepherding episodes in one :class:`World`.

What is particular to it: a generator per sub-environment (as ``SyncVectorEnv`` keeps),
batched actions, and Gymnasium's autoreset modes; the episodes themselves are
:mod:`.core`'s, so each is the single env's episode with the same seed, bit for bit.
"""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from ..scenario import MAX_EPISODES, Scenario, batch_problem
from .core import (
    OPTION_KEYWORDS,
    CopiedEpisodes,
    EpisodeCore,
    checked_batch,
    dog_action_space,
    dog_observation_space,
    env_options,
    env_scenario,
    episode_seed,
    seeded,
)

OWN_KEYWORDS = ("num_envs", "scenario", "autoreset_mode", "noise", *OPTION_KEYWORDS)
"""The constructor's parameters besides the scenario keywords."""


class ShepherdVectorEnv(CopiedEpisodes, EpisodeCore, gym.vector.VectorEnv):
    """K copies of :class:`~shepherd2d.ShepherdEnv` advanced together in one batched world.

    ## Description
    The single env's MDP (see :class:`~shepherd2d.ShepherdEnv`), K episodes at a time at
    the cost of one batched step.  Sub-environment i keeps its own generator, as each env
    of a ``SyncVectorEnv`` does: ``reset(seed=s)`` seeds it with ``s + i`` (or ``seed[i]``
    from a list) and every episode's seed is drawn from it.  So episode for episode the
    results are those of K separate ``ShepherdEnv`` with the same seeds, bit for bit (a
    test compares them with ``SyncVectorEnv`` step by step).

    ## Action Space
    ``MultiDiscrete([3] * K)`` (``single_action_space`` ``Discrete(3)``: 0 drive,
    1 collect, 2 rest): a ``(K,)`` integer array.  A float or bool array is a
    ``TypeError``, another shape or a value outside 0..2 a ``ValueError`` naming
    ``actions``; the world is unchanged.  With ``action="parametric"`` /
    ``"velocity"``: ``Box(-1, 1, (K, 5))`` / ``Box(-1, 1, (K, 2))``, float32
    (``single_action_space`` ``ShepherdEnv``'s, with its mappings): a ``(K, n)`` float
    array (or nested list of floats); an int, bool or other array is a ``TypeError``,
    another shape a ``ValueError`` naming ``actions``, an entry that is NaN or outside
    [-1, 1] a ``ValueError`` naming ``actions[i]``, the world unchanged.  Every row is
    checked, also that of a sub-environment whose action is ignored (below).  ``step``
    before ``reset`` (or after ``close``) raises
    :class:`~shepherd2d.envs.core.ResetNeededError`.

    ## Observation Space
    ``Box(0, 1, (K, 2), float32)`` (``single_observation_space`` ``Box(0, 1, (2,))``):
    each sub-environment's ``ShepherdEnv`` observation (``(K, 8)`` with
    ``observation="rich"``, ``Box(-1, 1, (K, 19))`` with ``observation="flock"``).

    ## Rewards
    ``ShepherdEnv``'s, per sub-environment: ``(D_{t-1} - D_t) / diagonal - 1 / max_steps``,
    ``+1`` on success, with ``D_t`` the true GCM -> goal distance (plus the shaping term
    with ``reward="shaped"``; summed over the held steps with ``decision_interval``).

    ## Starting State
    ``ShepherdEnv``'s, per sub-environment, from the episode seed drawn from its
    generator; after a reset ``info["seed"]`` (masked by ``"_seed"``) holds each new
    episode's seed.

    ## Episode End
    Per sub-environment ``ShepherdEnv``'s (``terminated`` on success, ``truncated`` after
    ``max_steps``); ``info`` holds ``"steps"`` (every sub-environment) and, masked by
    ``"_metrics"``, the ended episodes' ``"metrics"`` dicts.  An ended episode restarts
    by itself, as ``autoreset_mode`` says: Gymnasium 1.x's ``NEXT_STEP`` (default): the
    step after an episode ends returns the new episode's first observation with reward 0
    and no termination, and that sub-environment's action is ignored; or ``SAME_STEP``:
    the ended episode is replaced in the same step and its last observation and info are
    in ``info["final_obs"]`` / ``info["final_info"]`` (masked by ``"_final_obs"``).

    ## Arguments
    ``num_envs`` (K, 1..100000), ``autoreset_mode``, and ``ShepherdEnv``'s scenario
    arguments: ``scenario``, ``noise``, the RL options ``reward``, ``observation``,
    ``action`` and ``decision_interval`` (each sub-environment holds its action for k
    world steps or until its episode ends; an episode that ends early waits, inactive,
    for the others, and ``info["steps"]`` counts world steps), and every scenario keyword
    (``n_dogs`` must stay 1; obstacles that appear later are refused); a bad value is a
    ``ScenarioError`` from ``ShepherdVectorEnv`` naming the keyword, an unknown keyword a
    ``TypeError`` listing the accepted ones.  No rendering: ``render_mode`` is refused.
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP}  # noqa: RUF012

    def __init__(
        self,
        num_envs: int = 1,
        scenario: Scenario | str | os.PathLike[str] = "debie2021",
        *,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        noise: float | None = None,
        reward: str = "paper",
        observation: str = "paper",
        decision_interval: int = 1,
        action: str = "select",
        **scenario_fields: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer):
            raise TypeError(f"num_envs: expected an integer, got {type(num_envs).__name__}")
        if not 1 <= num_envs <= MAX_EPISODES:
            raise ValueError(f"num_envs: must lie in [1, {MAX_EPISODES}], got {num_envs}")
        mode = AutoresetMode(autoreset_mode)
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f"autoreset_mode: NEXT_STEP or SAME_STEP, got {mode}")
        if "render_mode" in scenario_fields:
            raise TypeError("ShepherdVectorEnv: no render_mode (render one ShepherdEnv instead)")
        self.options = env_options(
            "ShepherdVectorEnv", reward, observation, decision_interval, action
        )
        self.scenario = env_scenario(
            "ShepherdVectorEnv",
            scenario,
            noise=noise,
            keywords=scenario_fields,
            own_keywords=OWN_KEYWORDS,
        )
        if any(o.appear_at > 0 for o in self.scenario.obstacles):
            raise ValueError("obstacles: ShepherdVectorEnv refuses obstacles with appear_at > 0")
        problem = batch_problem(int(num_envs), self.scenario.n_sheep, self.scenario.n_dogs)
        if problem is not None:  # the K episodes are one batch: refused now, not at reset
            raise ValueError(f"num_envs: {problem}")
        self.num_envs = int(num_envs)
        self.autoreset_mode = mode
        self.metadata = {"autoreset_mode": mode}
        self.single_action_space = dog_action_space(self.options.action)
        self.single_observation_space = dog_observation_space(self.options.observation)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.world = None
        self._generators: list[np.random.Generator | None] = [None] * self.num_envs
        self._last_distance = np.zeros(self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=np.bool_)

    # ------------------------------------------------------------------ helpers

    def _episode_seed(self, i: int) -> int:
        gen = seeded(self._generators[i], None)
        self._generators[i] = gen
        return episode_seed(gen)

    def _seed_generators(self, seed: int | list[int | None] | None) -> None:
        if seed is None:
            return
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer | list | tuple):
            raise TypeError(f"seed: expected an int, a list of ints or None, got {seed!r}")
        seeds = (
            [int(seed) + i for i in range(self.num_envs)]
            if isinstance(seed, int | np.integer)
            else list(seed)
        )
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed: expected {self.num_envs} seeds, got {len(seeds)}")
        made = [None if s is None else seeded(None, s) for s in seeds]  # all checked first
        self._generators = [
            old if new is None else new for old, new in zip(self._generators, made, strict=True)
        ]

    # ------------------------------------------------------------------ API

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if options:
            raise ValueError(f"options: ShepherdVectorEnv takes none, got {sorted(options)}")
        self._journal_reset(seed=seed)
        self._seed_generators(seed)
        seeds = [self._episode_seed(i) for i in range(self.num_envs)]
        self._start_episodes(seeds)
        obs = self._features()
        self._autoreset[:] = False
        everyone = np.ones(self.num_envs, dtype=np.bool_)
        return obs, {"seed": np.asarray(seeds, dtype=np.int64), "_seed": everyone}

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        world = self._running_world()
        a = checked_batch(self.options.action, actions, self.num_envs)
        self._journal_step(a)
        reward, terminated, truncated, _ = self._hold(a[:, None])
        obs = self._features()
        ended = terminated | truncated
        info: dict[str, Any] = {
            "steps": world.steps.copy(),
            "_steps": np.ones(self.num_envs, dtype=np.bool_),
        }
        if ended.any():
            metrics = np.empty(self.num_envs, dtype=object)
            finished = world.metrics()
            for i in np.flatnonzero(ended):
                metrics[i] = finished[i].to_dict()
            info["metrics"], info["_metrics"] = metrics, ended.copy()
        if self.autoreset_mode == AutoresetMode.SAME_STEP and ended.any():
            final_obs = np.empty(self.num_envs, dtype=object)
            final_info = np.empty(self.num_envs, dtype=object)
            for i in np.flatnonzero(ended):
                final_obs[i] = obs[i].copy()
                final_info[i] = {"steps": int(world.steps[i]), "metrics": metrics[i]}
            info |= {"final_obs": final_obs, "_final_obs": ended.copy()}
            info |= {"final_info": final_info, "_final_info": ended.copy()}
        # NEXT_STEP: the episodes that ended on the last step begin now (they did not step:
        # reward 0, neither flag, as step_outcome gives an episode that was not running)
        restart = ended if self.autoreset_mode == AutoresetMode.SAME_STEP else self._autoreset
        if restart.any():
            which = np.flatnonzero(restart)
            seeds = [self._episode_seed(int(i)) for i in which]
            world.restart_episodes(which.tolist(), seeds)
            obs[which] = self._features()[which]
            self._restarted(which)
            seed_info = np.zeros(self.num_envs, dtype=np.int64)
            seed_info[which] = seeds
            info |= {"seed": seed_info, "_seed": restart.copy()}
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._autoreset = ended
        return obs, reward.astype(np.float64), terminated, truncated, info

    def close_extras(self, **kwargs: Any) -> None:
        self.world = None
