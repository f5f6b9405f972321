"""PettingZoo ``ParallelEnv``: M dogs, each choosing drive / collect / rest every step."""

from __future__ import annotations

import functools
import os
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from .env import (
    ACTIONS,
    EPISODE_SEEDS,
    _field_value,
    base_scenario,
    checked_action,
    scenario_with,
    step_outcome,
    true_distances,
)
from .observation import BEHAVIOURS
from .scenario import Scenario, ScenarioError
from .teams import own_inputs, team_decision
from .world import World


class ShepherdParallelEnv(ParallelEnv):
    """Several dogs herding one flock, one agent per dog.

    ## Agents
    ``dog_0 ... dog_{M-1}``; all act every step and all leave together when the episode
    ends.

    ## Action spaces
    ``Discrete(3)`` each: 0 drive, 1 collect, 2 rest (the values :class:`ShepherdEnv`
    accepts).  Where a behaviour takes a dog is the team's rule
    (:mod:`shepherd2d.teams`): a collecting dog fetches its own share's straggler, driving
    dogs spread on an arc behind the flock; with one dog, Strombom's targets.

    ## Observation spaces
    ``Box(0, 1, (2,), float32)`` each: the dog's own view, as the shared network sees it:
    distance GCM -> goal, and distance of its own share's straggler to the GCM, both over
    the paddock diagonal (perception noise applied per dog).  With M = 1 this is
    :class:`ShepherdEnv`'s observation.

    ## Rewards
    One team reward, the same for every dog: :class:`ShepherdEnv`'s (the true GCM's
    progress towards the goal over the diagonal, ``-1 / max_steps`` per step, ``+1`` on
    success).

    ## Start and end
    ``reset(seed=s)`` fixes the episode (same seed, same episode).  Every agent is
    terminated when every sheep is within the goal radius, truncated after
    ``max_steps``; ``infos`` then hold the episode metrics (per-dog lists included).

    ``n_dogs`` and the scenario keywords are :class:`ShepherdEnv`'s (``scenario``,
    ``noise``, ``n_sheep``, ...); without ``dog_start`` the dogs start side by side.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012
        "name": "shepherd2d_v0",
        "render_modes": ["rgb_array"],
        "render_fps": 30,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        n_dogs: int = 2,
        scenario: Scenario | str | os.PathLike[str] = "debie2021",
        *,
        noise: float | None = None,
        render_mode: str | None = None,
        **scenario_fields: Any,
    ) -> None:
        if isinstance(n_dogs, bool) or not isinstance(n_dogs, int | np.integer):
            raise TypeError(f"n_dogs: expected an integer, got {type(n_dogs).__name__}")
        if not 1 <= n_dogs <= 64:
            raise ValueError(f"n_dogs: must lie in [1, 64], got {n_dogs}")
        base, fields = base_scenario(scenario, noise, scenario_fields, "ShepherdParallelEnv")
        starts = fields.pop("dog_start", None)
        single = scenario_with(base, fields)  # n_dogs is refused there: ours is n_dogs
        if starts is None:
            self.scenario = single.with_dogs(int(n_dogs))
        else:
            try:
                self.scenario = single.replace(
                    n_dogs=int(n_dogs), dog_start=_field_value("dog_start", starts)
                )
            except ScenarioError as exc:
                raise ScenarioError("ShepherdParallelEnv", "dog_start", exc.message) from None
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: expected one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.possible_agents = [f"dog_{j}" for j in range(int(n_dogs))]
        self.agents: list[str] = []
        self.world: World | None = None
        self._np_random: np.random.Generator | None = None
        self._last_distance = 0.0
        self._renderer: Any = None

    @functools.cache  # noqa: B019 - one space object per agent, as the API asks
    def observation_space(self, agent: str) -> spaces.Box:
        return spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32)

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Discrete:
        return spaces.Discrete(len(ACTIONS))

    def _observations(self) -> dict[str, np.ndarray]:
        assert self.world is not None
        _, inputs = own_inputs(self.world.observe())
        features = np.clip(inputs[0], 0.0, 1.0).astype(np.float32)
        return {a: features[j] for j, a in enumerate(self.possible_agents)}

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        if seed is not None or self._np_random is None:
            self._np_random, _ = seeding.np_random(seed)
        episode_seed = int(self._np_random.integers(0, EPISODE_SEEDS))
        self.world = World(self.scenario, [episode_seed])
        self.agents = list(self.possible_agents)
        observations = self._observations()
        self._last_distance = float(true_distances(self.world)[0])
        return observations, {a: {"seed": episode_seed} for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if self.world is None or not self.agents:
            raise RuntimeError("step: no episode running; call reset()")
        if not isinstance(actions, dict):
            raise TypeError(
                f"actions: expected a dict agent -> action, got {type(actions).__name__}"
            )
        missing = [a for a in self.agents if a not in actions]
        extra = [a for a in actions if a not in self.agents]
        if missing or extra:
            raise ValueError(f"actions: missing {missing}, unknown {extra}")
        behaviour = np.array(
            [[checked_action(actions[a]) for a in self.possible_agents]], dtype=np.int64
        )
        world = self.world
        world.step(team_decision(world.observe(), behaviour))
        observations = self._observations()
        distance, rewards_, terms_, truncs_ = step_outcome(
            world, np.array([self._last_distance]), np.ones(1, dtype=np.bool_)
        )
        self._last_distance = float(distance[0])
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
        rewards = dict.fromkeys(agents, float(reward))
        terms = dict.fromkeys(agents, terminated)
        truncs = dict.fromkeys(agents, truncated)
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terms, truncs, infos

    def render(self) -> np.ndarray | None:
        if self.render_mode is None or self.world is None:
            return None
        if self._renderer is None:
            from .render import Renderer

            self._renderer = Renderer(self.scenario)
        return self._renderer.frame(self.world, 0, policy_name="parallel env")

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def parallel_env(n_dogs: int = 2, **kwargs: Any) -> ShepherdParallelEnv:
    """``ShepherdParallelEnv(n_dogs, **kwargs)``: the PettingZoo convention's constructor."""
    return ShepherdParallelEnv(n_dogs, **kwargs)
