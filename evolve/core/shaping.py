"""The learner's potential-based reward (``evolve-ppo --reward potential``).

Ng, Harada and Russell (1999): adding ``F(s, s') = gamma Phi(s') - Phi(s)`` to an MDP's
reward, with ``gamma`` the discount the learner optimises and ``Phi = 0`` in terminal
states, changes no policy's ranking: over an episode the discounted terms telescope to
``gamma^T Phi(s_T) - Phi(s_0)``, which is ``-Phi(s_0)`` (fixed by the start) for one that
ends in success, and the bootstrapped value at a time-limit cut carries the
``gamma^T Phi(s_T)`` on.  The env's own ``reward="shaped"`` adds ``Phi(s') - Phi(s)``:
potential-based for discount 1 only (with PPO's ``gamma`` < 1 it also pays
``(gamma - 1) Phi(s')`` a decision, docs/envs.md); this is the same potential in the form
that keeps the guarantee under the discount PPO optimises.

- ``Phi`` is :func:`shepherd2d.envs.core.potentials`: ``-SHAPING_SCALE (route(GCM) +
  excess) / diagonal``, ``SHAPING_SCALE`` = 10, the route length from the *true* GCM to
  the goal (the straight distance in open ground) and how far the furthest *true* sheep
  lies beyond f_N of it; 0 in the success state.  It reads the world, not the
  observation: the reward is for training only (the actor sees only its observation).
- The base reward is the paper's (``reward="paper"``: ``(D_{t-1} - D_t) / diagonal -
  1 / max_steps`` a world step, ``+1`` on success, summed over a decision's held steps),
  so the success bonus is the paper's ``+1``.
- One env step is one decision (``decision_interval`` world steps), and ``gamma`` is per
  decision, as PPO discounts: ``F = gamma Phi(s_end) - Phi(s_start)`` once per env step.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from shepherd2d.envs.core import potentials
from shepherd2d.envs.vector import ShepherdVectorEnv
from shepherd2d.scenario import Scenario
from shepherd2d.world import World


class PotentialShapedVectorEnv(ShepherdVectorEnv):
    """:class:`~shepherd2d.ShepherdVectorEnv` with the paper's reward plus ``gamma
    Phi(s') - Phi(s)`` per env step (module docstring): ``Phi`` of the state after the
    env step's held world steps, taken before an ended episode restarts (0 when it ended
    in success), less ``Phi`` of the state the step started from.  Everything else is the
    vector env's: its episodes, observations, actions and autoreset modes, step for
    step."""

    def __init__(
        self,
        num_envs: int = 1,
        scenario: Scenario | str | os.PathLike[str] = "debie2021",
        *,
        gamma: float,
        **kwargs: Any,
    ) -> None:
        if kwargs.get("reward", "paper") != "paper":
            raise ValueError("reward: the shaping is added to the paper's reward; give no other")
        if isinstance(gamma, bool) or not isinstance(gamma, int | float) or not 0 <= gamma <= 1:
            raise ValueError(f"gamma: expected a number in [0, 1], got {gamma!r}")
        super().__init__(num_envs, scenario, **kwargs)
        self.gamma = float(gamma)
        self._potential = np.zeros(self.num_envs)

    def _start_episodes(self, seeds: Sequence[int]) -> World:
        world = super()._start_episodes(seeds)
        self._potential = potentials(world)
        return world

    def _restarted(self, which: np.ndarray) -> None:
        super()._restarted(which)
        assert self.world is not None
        self._potential[which] = potentials(self.world)[which]

    def _hold(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        reward, terminated, truncated, started = super()._hold(actions)
        assert self.world is not None
        after = np.where(terminated, 0.0, potentials(self.world))  # Phi = 0 at success
        reward = reward + np.where(started, self.gamma * after - self._potential, 0.0)
        self._potential = np.where(started, after, self._potential)
        return reward, terminated, truncated, started


__all__ = ["PotentialShapedVectorEnv"]
