"""PettingZoo ``ParallelEnv``: M dogs, each choosing drive / collect / rest every step (or,
as an option, a behaviour with its parameters, or its velocity).

What is particular to it: one agent per dog, actions and observations as dicts, and
the team's rule (:mod:`shepherd2d.teams`) turning M behaviours into targets; the
episode itself is :mod:`.core`'s, so with one dog it is the single env's, bit for bit.
"""

from __future__ import annotations

import functools
import os
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ..observation import BEHAVIOURS, Decision
from ..scenario import MAX_DOGS, Scenario
from ..teams import own_inputs, team_decision
from .core import (
    PARALLEL_REFUSED,
    RENDER_MODES,
    CopiedEpisodes,
    EpisodeCore,
    RgbArrayRendering,
    as_observation,
    checked_dog_action,
    counted_behaviour,
    dog_action_space,
    dog_observation_space,
    env_options,
    env_scenario,
    episode_seed,
    observed_features,
    seeded,
)

OWN_KEYWORDS = (
    "n_dogs",
    "scenario",
    "noise",
    "observation",
    "action",
    "render_mode",
    "render_size",
)
"""The constructor's parameters besides the scenario keywords (``n_dogs`` is one)."""


class ShepherdParallelEnv(CopiedEpisodes, EpisodeCore, RgbArrayRendering, ParallelEnv):
    """Several dogs herding one flock, one agent per dog.

    ## Description
    The single env's MDP (:class:`~shepherd2d.ShepherdEnv`) with M dogs: ``dog_0 ...
    dog_{M-1}``, all acting every step and all leaving together when the episode ends.
    Where a behaviour takes a dog is the team's rule (:mod:`shepherd2d.teams`): a
    collecting dog fetches its own share's straggler, driving dogs spread on an arc
    behind the flock; with one dog, Strombom's targets (and ``ShepherdEnv``'s episode).

    ## Action Spaces
    ``Discrete(3)`` each (``action="select"``, the default): 0 drive, 1 collect, 2 rest,
    accepted as ``ShepherdEnv`` accepts its action; where a behaviour takes the dog is
    the team's rule.  ``action="parametric"``: ``Box(-1, 1, (5,), float32)`` each,
    ``ShepherdEnv``'s mapping on the dog's own view (its behaviour, its own drive angle,
    its collect choice among the sheep furthest from its own perceived GCM; no team
    rule).  ``action="velocity"``: ``Box(-1, 1, (2,), float32)`` each, the dog's
    velocity as in ``ShepherdEnv``.  ``step`` takes a dict agent -> action holding every
    agent: not a dict is a ``TypeError``, a missing or unknown agent a ``ValueError``,
    and a bad action the ``TypeError`` / ``ValueError`` of ``ShepherdEnv`` naming
    ``actions['dog_j']``; the world is unchanged.  ``step`` before ``reset`` or after the
    episode ended raises :class:`~shepherd2d.envs.core.ResetNeededError` (Gymnasium's
    ``ResetNeeded`` and a ``RuntimeError``).

    ## Observation Spaces
    ``Box(0, 1, (2,), float32)`` each: the dog's own view, as the shared network sees it:
    distance GCM -> goal, and distance of its own share's straggler to the GCM, both over
    the paddock diagonal (perception noise applied per dog).  With M = 1 this is
    ``ShepherdEnv``'s observation.  ``observation="rich"``: ``Box(0, 1, (8,))`` each,
    the dog's row of :func:`~shepherd2d.observation.rich_features` (its own furthest
    sheep, not its share's); ``observation="flock"``: ``Box(-1, 1, (F,))`` each, F =
    19 + 2 (M - 1), the dog's row of :func:`~shepherd2d.observation.flock_features`: the
    flock in its own frame, the other dogs included.

    ## Rewards
    One team reward, the same for every dog: ``ShepherdEnv``'s (the true GCM's progress
    towards the goal over the diagonal, ``-1 / max_steps`` per step, ``+1`` on success).

    ## Starting State
    Sheep uniform in the spawn box, the dogs at ``dog_start`` (without it, side by side,
    4 m apart, from the scenario's first start).  ``reset(seed=s)`` fixes the episode
    (same seed, same episode); ``infos[agent]["seed"]`` is the episode's seed.

    ## Episode End
    Every agent is terminated when every sheep is within the goal radius, truncated
    after ``max_steps``; ``agents`` is then empty and ``infos`` hold the episode metrics
    (per-dog lists included).

    ## Arguments
    ``n_dogs`` (M, 1..64), then ``ShepherdEnv``'s: ``scenario``, ``noise``, every
    scenario keyword but ``n_dogs`` (``n_sheep``, ``dog_start`` with M points, ...),
    the RL options ``observation`` and ``action`` (``reward`` and ``decision_interval``
    are refused: the rewards and steps are the paper's), ``render_mode``
    (``"rgb_array"``: ``render()`` draws every dog) and ``render_size``.  A bad value is
    a ``ScenarioError`` from ``ShepherdParallelEnv`` naming the keyword; an unknown
    keyword a ``TypeError`` listing the accepted ones.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012
        "name": "shepherd2d_v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": 30,
        "is_parallelizable": True,
    }
    _frame_label = "parallel env"

    def __init__(
        self,
        n_dogs: int = 2,
        scenario: Scenario | str | os.PathLike[str] = "debie2021",
        *,
        noise: float | None = None,
        observation: str = "paper",
        action: str = "select",
        render_mode: str | None = None,
        render_size: tuple[int, int] = (640, 640),
        **scenario_fields: Any,
    ) -> None:
        if isinstance(n_dogs, bool) or not isinstance(n_dogs, int | np.integer):
            raise TypeError(f"n_dogs: expected an integer, got {type(n_dogs).__name__}")
        if not 1 <= n_dogs <= MAX_DOGS:
            raise ValueError(f"n_dogs: must lie in [1, {MAX_DOGS}], got {n_dogs}")
        given = [k for k in PARALLEL_REFUSED if k in scenario_fields]
        if given:
            raise TypeError(
                f"ShepherdParallelEnv: {', '.join(given)}: an option of ShepherdEnv and "
                "ShepherdVectorEnv only (the multi-dog env's rewards and steps are the "
                "paper's)"
            )
        self.options = env_options("ShepherdParallelEnv", observation=observation, action=action)
        self.scenario = env_scenario(
            "ShepherdParallelEnv",
            scenario,
            noise=noise,
            keywords=scenario_fields,
            own_keywords=OWN_KEYWORDS,
            n_dogs=int(n_dogs),
        )
        self._set_rendering(render_mode, render_size)
        self.possible_agents = [f"dog_{j}" for j in range(int(n_dogs))]
        self.agents: list[str] = []
        self.world = None
        self._np_random: np.random.Generator | None = None
        self._last_distance = np.zeros(1)

    @functools.cache  # noqa: B019 - one space object per agent, as the API asks
    def observation_space(self, agent: str) -> spaces.Box:
        return dog_observation_space(self.options.observation, len(self.possible_agents))

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Discrete | spaces.Box:
        return dog_action_space(self.options.action)

    def _observations(self) -> dict[str, np.ndarray]:
        assert self.world is not None
        seen = self.world.observe()
        if self.options.observation == "paper":
            features = as_observation(own_inputs(seen)[1][0])
        else:
            features = observed_features(self.options.observation, seen)[0]
        return {a: features[j] for j, a in enumerate(self.possible_agents)}

    def _decision(self, actions: np.ndarray) -> Decision:
        """The team's rule for chosen behaviours (``"select"``); a Box mode's own mapping
        (:func:`~shepherd2d.envs.core.mode_decision`) otherwise."""
        assert self.world is not None
        if self.options.action == "select":
            return team_decision(self.world.observe(), actions)
        return super()._decision(actions)

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        self._journal_reset(seed=seed, options=options)
        self._np_random = seeded(self._np_random, seed)
        seed_of_episode = episode_seed(self._np_random)
        self._start_episodes([seed_of_episode])
        self.agents = list(self.possible_agents)
        return self._observations(), {a: {"seed": seed_of_episode} for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        world = self._running_world(ended=not self.agents)
        if not isinstance(actions, dict):
            raise TypeError(
                f"actions: expected a dict agent -> action, got {type(actions).__name__}"
            )
        missing = [a for a in self.agents if a not in actions]
        extra = [a for a in actions if a not in self.agents]
        if missing or extra:
            raise ValueError(f"actions: missing {missing}, unknown {extra}")
        mode = self.options.action
        checked = [
            checked_dog_action(mode, actions[a], f"actions[{a!r}]") for a in self.possible_agents
        ]
        held = np.array([checked], dtype=np.int64 if mode == "select" else np.float64)
        behaviour = counted_behaviour(mode, held)
        self._journal_step(actions)
        rewards_, terms_, truncs_, _ = self._hold(held)
        observations = self._observations()
        reward, terminated, truncated = float(rewards_[0]), bool(terms_[0]), bool(truncs_[0])
        infos: dict[str, dict[str, Any]] = {
            a: {"behaviour": BEHAVIOURS[int(behaviour[0, j])], "steps": int(world.steps[0])}
            for j, a in enumerate(self.agents)
        }
        if terminated or truncated:
            metrics = world.metrics()[0].to_dict()
            for a in self.agents:
                infos[a]["metrics"] = metrics
        agents = self.agents
        rewards = dict.fromkeys(agents, reward)
        terms = dict.fromkeys(agents, terminated)
        truncs = dict.fromkeys(agents, truncated)
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terms, truncs, infos


def parallel_env(n_dogs: int = 2, **kwargs: Any) -> ShepherdParallelEnv:
    """``ShepherdParallelEnv(n_dogs, **kwargs)``: the PettingZoo convention's constructor."""
    return ShepherdParallelEnv(n_dogs, **kwargs)
