"""The Gymnasium environment: one dog choosing drive / collect / rest every step (or, as
an option, a behaviour with its parameters, or its velocity).

What is particular to it: one episode at a time, the action as a scalar, its state as an
object (``get_state`` / ``set_state``) and exact copies (``pickle`` / ``copy.deepcopy``
carry a world snapshot); the rest is :mod:`.core`.
"""

from __future__ import annotations

import copy
import hashlib
import os
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from ..observation import BEHAVIOURS
from ..scenario import Scenario
from ..snapshot import WorldSnapshot, snapshot_support
from ..world import World
from .core import (
    OPTION_KEYWORDS,
    PAPER_OPTIONS,
    RENDER_MODES,
    EnvOptions,
    EpisodeCore,
    RgbArrayRendering,
    checked_dog_action,
    counted_behaviour,
    dog_action_space,
    dog_observation_space,
    env_options,
    env_scenario,
    episode_seed,
    mode_decision,
)

OWN_KEYWORDS = ("scenario", "noise", "render_mode", "render_size", *OPTION_KEYWORDS)
"""The constructor's parameters besides the scenario keywords."""


class ShepherdEnv(EpisodeCore, RgbArrayRendering, gym.Env):
    """Shepherding as the paper's MDP (Section III), on the pymunk world.

    ## Description
    One dog herds a flock of ``n_sheep`` sheep (the Strombom rule with the paper's
    noise) in a square paddock towards a goal; every step it chooses a behaviour, and
    where that behaviour takes it is Strombom's rule (driving from behind the flock,
    collecting the furthest perceived sheep).

    ## Action Space
    ``Discrete(3)`` (``action="select"``, the default): 0 drive, 1 collect (the furthest
    perceived sheep), 2 rest.  Accepted: a Python int or NumPy integer scalar in 0..2, or
    a 0-d / one-element integer array (``np.array(2)``, ``np.array([2])``).

    ``action="parametric"``: ``Box(-1, 1, (5,), float32)``, [score drive, score collect,
    score rest, drive angle, collect choice]: the behaviour is the argmax of the three
    scores (ties to the lower code); a driving dog's point is turned round the GCM by
    ``angle * pi / 2`` (anticlockwise for positive); a collecting dog fetches, among the
    ``FLOCK_SHEEP`` (5) perceived sheep furthest from the perceived GCM, the one of rank
    ``min(4, floor((x + 1) / 2 * 5))`` (``x = -1`` the furthest, ``x = 1`` the fifth; the
    order of the ``"flock"`` observation's sheep columns).

    ``action="velocity"``: ``Box(-1, 1, (2,), float32)``, the dog's velocity (paddock x,
    y) as a fraction of its top speed ``delta_s``; a vector of the square longer than 1 is
    scaled to length 1 (the disc is the dog's reach).  The physics alone moves the dog
    (walls, obstacles and sheep are solid; no planner, stop rule or heading noise); the
    step counts as ``drive``, or ``rest`` for exactly (0, 0).

    A Box action is a NumPy float array (any float dtype) or a list/tuple of floats of
    the Box's shape.  Anything else is refused before the world moves, with a
    ``TypeError`` (for ``Discrete``: bools, floats even when whole, strings, non-integer
    arrays; for a Box: ints, bools, strings, non-float arrays) or a ``ValueError``
    (out of range, NaN, other shapes) naming ``action``; the env is unchanged and can go
    on.  ``step`` before ``reset`` or after ``terminated`` / ``truncated`` raises
    :class:`~shepherd2d.envs.core.ResetNeededError` (Gymnasium's ``ResetNeeded`` and a
    ``RuntimeError``).

    ## Observation Space
    ``Box(0, 1, (2,), float32)``: distance GCM -> goal and distance furthest sheep -> GCM,
    both as the dog perceives them (perception noise applied), divided by the paddock
    diagonal.  With ``observation="rich"``: ``Box(0, 1, (8,), float32)``, the columns of
    :data:`shepherd2d.observation.RICH_FEATURES` (the two above first).  With
    ``observation="flock"``: ``Box(-1, 1, (19,), float32)``, the columns of
    :func:`shepherd2d.observation.flock_feature_names` (the flock in a frame aligned with
    where it heads: the dog, the GCM in the paddock, the heading, the spread, the five
    furthest sheep; docs/envs.md has the table).

    ## Rewards
    Per step ``-1 / max_steps`` plus the progress of the GCM towards the goal,
    ``(D_{t-1} - D_t) / diagonal``; on success a bonus of ``1``.  ``D_t`` is the *true*
    distance from the mean of the sheep positions to the goal, not the perceived one:
    the observation stays noisy (a POMDP), but a reward from the perceived distance
    would under perception noise 0.5 have a spread ~68 times the true progress.
    Summed over an episode: ``(D_0 - D_T) / diagonal - T / max_steps + 1[success]``;
    fewer steps and a GCM closer to the goal score higher, as in Eq. 14 (with the sign
    the text means).  ``reward="shaped"`` adds a potential-based term on the route
    distance of the GCM and the straggler's excess over f_N
    (:func:`shepherd2d.envs.core.potentials`; docs/envs.md has why and what it keeps).

    ## Starting State
    Sheep uniform in the scenario's spawn box, the dog at its start position.  Each
    ``reset`` draws the episode's seed from the env's generator (``np_random``, seeded
    by ``reset(seed=s)``), so the same seed gives the same episode; ``info["seed"]`` is
    the episode's seed.

    ## Episode End
    ``terminated`` when every sheep is within the goal radius; ``truncated`` when
    ``max_steps`` steps have been taken.  The final ``info`` holds the episode metrics;
    every ``info`` holds ``"behaviour"`` and ``"steps"``.

    ## Arguments
    ``scenario``: a :class:`Scenario`, a preset or example name or a TOML path.  Every
    field of :class:`Scenario` but ``name`` is also a keyword (``n_sheep=30``,
    ``goal_radius``, ``paddock_size``, ``max_steps``, ``actuation_noise``,
    ``perception_noise``, ``goal``, ``spawn``, ``dog_start``, ``n_dogs`` (must stay 1),
    ``model=ModelParams(...)``, ``obstacles=[...]``), type-checked and validated by
    ``Scenario.replace``: a bad value is a :class:`ScenarioError` from ``ShepherdEnv``
    naming the keyword, never clamped; ``None`` keeps the scenario's value; an unknown
    keyword is a ``TypeError`` listing the accepted ones.  ``noise`` is short for
    ``actuation_noise``.  ``render_mode``: ``"rgb_array"`` (``render()`` returns an
    ``(H, W, 3)`` uint8 frame); ``render_size``: its ``(W, H)``, each a multiple of 16.
    The RL options, all off by default (:class:`~shepherd2d.envs.core.EnvOptions`):
    ``reward`` (``"paper"`` or ``"shaped"``), ``observation`` (``"paper"``, ``"rich"``
    or ``"flock"``), ``action`` (``"select"``, ``"parametric"`` or ``"velocity"``) and
    ``decision_interval`` (k >= 1: each action is held for k world steps, or until the
    episode ends; the reward is their sum and ``info["steps"]`` counts world steps; a
    held parametric action's collect choice is a rank, re-read at every world step).

    ## State and copies
    ``get_state()`` returns an :class:`EnvState`, an opaque object holding a snapshot of
    the world (:meth:`World.snapshot`: bodies, engine contact state, random streams,
    counters, obstacles) and the env's own fields (episode seed, step count, ``np_random``
    and whether the episode has ended); ``set_state(state)`` puts it back, and the env
    then continues bit for bit as it did from there, given the same actions.  Gymnasium
    has no standard for this; the state pickles, and is for an env of the same scenario.
    ``pickle`` and ``copy.deepcopy`` give an exact, independent copy the same way, so
    changes made through ``env.world`` (``set_state``, ``add_obstacle``, ``set_noise``)
    travel with it.  The renderer is not copied; the copy makes its own on the first
    ``render``.  Where the installed pymunk is not verified for snapshots
    (``shepherd2d.snapshot.snapshot_support()``), ``get_state`` raises and a copy
    replays the episode's actions instead, which refuses a world changed other than
    through ``step``.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": list(RENDER_MODES), "render_fps": 30}

    def __init__(
        self,
        scenario: Scenario | str | os.PathLike[str] = "debie2021",
        *,
        noise: float | None = None,
        reward: str = "paper",
        observation: str = "paper",
        decision_interval: int = 1,
        action: str = "select",
        render_mode: str | None = None,
        render_size: tuple[int, int] = (640, 640),
        **scenario_fields: Any,
    ) -> None:
        self.options = env_options("ShepherdEnv", reward, observation, decision_interval, action)
        self.scenario = env_scenario(
            "ShepherdEnv",
            scenario,
            noise=noise,
            keywords=scenario_fields,
            own_keywords=OWN_KEYWORDS,
        )
        self._set_rendering(render_mode, render_size)
        self.action_space = dog_action_space(self.options.action)
        self.observation_space = dog_observation_space(self.options.observation)
        self.world = None
        self._last_distance = np.zeros(1)
        self._episode_over = False
        # What rebuilds the world exactly (pickling): the seed and the actions since reset
        # (checked: ints, or float64 arrays of a Box mode).
        self._episode_seed: int | None = None
        self._actions: list[int | np.ndarray] = []

    def _obs(self) -> np.ndarray:
        return self._features()[0]

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        seed_of_episode = episode_seed(self.np_random)
        self._start_episodes([seed_of_episode])
        self._episode_seed, self._actions = seed_of_episode, []
        self._episode_over = False
        return self._obs(), {"seed": seed_of_episode}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        world = self._running_world(ended=self._episode_over)
        # checked before anything changes: a refused action is a no-op
        a = checked_dog_action(self.options.action, action)
        held = _per_dog(a)
        rewards, terms, truncs, _ = self._hold(held)
        self._actions.append(a)
        obs = self._obs()
        reward, terminated, truncated = float(rewards[0]), bool(terms[0]), bool(truncs[0])
        self._episode_over = terminated or truncated
        code = int(counted_behaviour(self.options.action, held)[0, 0])
        info = {"behaviour": BEHAVIOURS[code], "steps": int(world.steps[0])}
        if terminated or truncated:
            info["metrics"] = world.metrics()[0].to_dict()
        return obs, reward, terminated, truncated, info

    # ------------------------------------------------------------------ state

    def get_state(self) -> EnvState:
        """The env's state: a world snapshot and the env's own fields (see "State and
        copies").  Taking it changes nothing."""
        generator = self._np_random
        return EnvState(
            scenario=self.scenario,
            options=self.options,
            world=None if self.world is None else self.world.snapshot(),
            episode_seed=self._episode_seed,
            steps=None if self.world is None else int(self.world.steps[0]),
            episode_over=self._episode_over,
            np_random=None if generator is None else copy.deepcopy(generator),
            np_random_seed=self._np_random_seed,
            last_distance=self._last_distance.copy(),
            actions=tuple(self._actions),
            last_potential=None if self._last_potential is None else self._last_potential.copy(),
        )

    def set_state(self, state: EnvState) -> None:
        """Put back a state from ``get_state`` (of an env of the same scenario); the env
        continues as the one it was taken of did.  A wrong object or scenario is a
        TypeError or ValueError, and then nothing has changed."""
        if not isinstance(state, EnvState):
            raise TypeError(f"set_state: expected an EnvState, got {type(state).__name__}")
        if state.scenario != self.scenario:
            raise ValueError("set_state: the state is of an env of another scenario")
        if state.options != self.options:
            raise ValueError("set_state: the state is of an env of other options")
        if state.world is not None:
            world = self.world
            if world is None:
                world = World(self.scenario, [state.episode_seed])
            world.restore(state.world, into=[0])
            self.world = world
        else:
            self.world = None
        self._np_random = None if state.np_random is None else copy.deepcopy(state.np_random)
        self._np_random_seed = state.np_random_seed
        self._episode_seed = state.episode_seed
        self._episode_over = state.episode_over
        self._last_distance = state.last_distance.copy()
        self._last_potential = None if state.last_potential is None else state.last_potential.copy()
        self._actions = list(state.actions)

    # ------------------------------------------------------------------ pickling

    def __getstate__(self) -> dict[str, Any]:
        """Everything but the world and the renderer (pymunk spaces and pygame surfaces
        do not pickle); the world travels as a snapshot, rebuilt on unpickling (where
        snapshots are not supported: the actions since reset, to be replayed, and a
        fingerprint that checks the replay)."""
        state = self.__dict__.copy()
        state["world"] = None
        state["_renderer"] = None
        if self.world is not None and snapshot_support()[0]:
            state["_world_snapshot"] = self.world.snapshot()
        elif self.world is not None:
            state["_world_fingerprint"] = _fingerprint(self.world)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Rebuild the world: a new world of the episode's seed into which the snapshot
        is restored, bit for bit the pickled one (``np_random`` travels in the state, so
        a later ``reset()`` without a seed continues identically too)."""
        snapshot = state.pop("_world_snapshot", None)
        fingerprint = state.pop("_world_fingerprint", None)
        self.__dict__.update(state)
        if self._episode_seed is None:
            return
        world = World(self.scenario, [self._episode_seed])
        if snapshot is not None:
            world.restore(snapshot)
            self.world = world
            return
        world.observe()  # the order of draws reset() and step() make
        for a in self._actions:
            for _ in range(self.options.decision_interval):
                if not world.active[0]:
                    break
                world.step(mode_decision(self.options.action, _per_dog(a), world))
            world.observe()
        if fingerprint is not None and _fingerprint(world) != fingerprint:
            raise RuntimeError(
                "ShepherdEnv: replaying the episode did not reproduce the pickled world "
                "(was env.world changed other than through step(), e.g. set_state or "
                "add_obstacle?)"
            )
        self.world = world


@dataclass(frozen=True, eq=False)
class EnvState:
    """A :class:`ShepherdEnv`'s state (``get_state`` / ``set_state``): opaque, picklable
    (NumPy arrays, the scenario, numbers and a NumPy generator)."""

    scenario: Scenario
    world: WorldSnapshot | None
    """The world's snapshot (None before the first ``reset``)."""
    episode_seed: int | None
    steps: int | None
    """Steps taken in the episode (for reading; the snapshot holds the counter)."""
    episode_over: bool
    np_random: np.random.Generator | None
    """A copy of the env's generator (the next ``reset()``'s seed comes from it)."""
    np_random_seed: int | None
    last_distance: np.ndarray
    """The true GCM-goal distance the next reward is scored from."""
    actions: tuple[int | np.ndarray, ...]
    """The actions since ``reset``, checked (for the replay where snapshots are not
    supported)."""
    options: EnvOptions = PAPER_OPTIONS
    """The env's RL options (a state is for an env of the same ones)."""
    last_potential: np.ndarray | None = None
    """The shaping potential the next reward is scored from (``reward="shaped"``)."""


def _per_dog(action: int | np.ndarray) -> np.ndarray:
    """A checked action as the one episode's one dog's: (1, 1) int64 codes or (1, 1, n)
    floats (what :meth:`EpisodeCore._hold` and the replay of ``__setstate__`` step)."""
    if isinstance(action, np.ndarray):
        return action[None, None, :]
    return np.array([[action]], dtype=np.int64)


def _fingerprint(world: World) -> str:
    """Digest of the world's state: positions, headings, random streams, counters, obstacles."""
    digest = hashlib.sha256()
    for array in (world.pos, world.heading, world.rng, world.steps, world.counts, world.path):
        digest.update(np.ascontiguousarray(array).tobytes())
    seen = world.last_observation
    if seen is not None:
        digest.update(np.ascontiguousarray(seen.perceived).tobytes())
    digest.update(repr((world.t, world.obstacles, None if seen is None else seen.step)).encode())
    return digest.hexdigest()
