"""Gymnasium environment: one dog choosing drive / collect / rest every step."""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import reprlib
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import register_env
from .observation import BEHAVIOURS, COLLECT, DRIVE, REST, Decision
from .obstacles import CircleObstacle, PolygonObstacle
from .params import ModelParams
from .scenario import SCENARIO_FIELDS, Scenario, ScenarioError, load_scenario
from .world import World

ACTIONS = (DRIVE, COLLECT, REST)
"""The codes of ``Discrete(3)``: 0 drive, 1 collect, 2 rest."""
EPISODE_SEEDS = 2**63 - 1
"""Every env draws its episodes' seeds from its generator below this, so the single,
vector and PettingZoo envs give one seed the same episode."""


SCENARIO_KWARGS: tuple[str, ...] = tuple(
    f.name for f in dataclasses.fields(Scenario) if f.name != "name"
)
"""Scenario fields the constructor takes as keyword arguments (``name`` says where a
scenario came from, so it is not one)."""

_SOURCE = "ShepherdEnv"
_KIND = {f.attr: f.kind for f in SCENARIO_FIELDS} | {"model": "model", "obstacles": "obstacles"}
_ATTR_OF_PATH = {f.path: f.attr for f in SCENARIO_FIELDS}


def _fail(name: str, message: str) -> None:
    raise ScenarioError(_SOURCE, name, message)


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.number):
        _fail(name, f"expected a number, got {reprlib.repr(value)} ({type(value).__name__})")
    if isinstance(value, complex | np.complexfloating) or not math.isfinite(value):
        _fail(name, f"expected a finite real number, got {value!r}")
    return float(value)


def _integer(name: str, value: Any) -> int:
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        _fail(name, f"expected an integer, got {reprlib.repr(value)} ({type(value).__name__})")
    return int(value)


def _sequence(name: str, value: Any, what: str) -> list[Any]:
    if not isinstance(value, list | tuple | np.ndarray):
        _fail(name, f"expected {what}, got {reprlib.repr(value)} ({type(value).__name__})")
    return list(value)


def _point(name: str, value: Any) -> tuple[float, float]:
    items = _sequence(name, value, "a point (x, y)")
    if len(items) != 2:
        _fail(name, f"expected a point (x, y), got {len(items)} values")
    return (_number(f"{name}[0]", items[0]), _number(f"{name}[1]", items[1]))


def _field_value(name: str, value: Any) -> Any:
    """A scenario keyword's value in the type :class:`Scenario` holds, or a
    :class:`ScenarioError` naming it.  ``Scenario.replace`` checks ranges and consistency
    but not types, and a wrong type (``n_sheep=30.5``, ``True``, ``"30"``) would otherwise
    slip through validation or fail deep in the simulator."""
    kind = _KIND.get(name)
    if kind == "number":
        return _number(name, value)
    if kind == "integer":
        return _integer(name, value)
    if kind == "point":
        return _point(name, value)
    if kind in ("points", "box"):
        items = _sequence(name, value, "a sequence of points")
        if kind == "box" and len(items) != 2:
            _fail(name, "expected ((xmin, ymin), (xmax, ymax))")
        return tuple(_point(f"{name}[{i}]", p) for i, p in enumerate(items))
    if kind == "model":
        if not isinstance(value, ModelParams):
            _fail(name, f"expected a ModelParams, got {type(value).__name__}")
        return value
    if kind == "obstacles":
        items = _sequence(name, value, "a sequence of CircleObstacle / PolygonObstacle")
        for i, obstacle in enumerate(items):
            if not isinstance(obstacle, CircleObstacle | PolygonObstacle):
                _fail(f"{name}[{i}]", f"expected an obstacle, got {type(obstacle).__name__}")
        return tuple(items)
    return value  # a field this module does not know yet: Scenario.replace judges it


def scenario_with(base: Scenario, fields: dict[str, Any]) -> Scenario:
    """``base`` with the constructor's scenario keywords applied (``None``: keep the
    scenario's value), validated by ``Scenario.replace``; errors name the keyword."""
    unknown = sorted(set(fields) - set(SCENARIO_KWARGS))
    if unknown:
        accepted = ", ".join(["scenario", "noise", "render_mode", "render_size", *SCENARIO_KWARGS])
        raise TypeError(
            f"ShepherdEnv: unexpected keyword argument(s) {', '.join(unknown)}; "
            f"accepted: {accepted}"
        )
    changes = {k: _field_value(k, v) for k, v in fields.items() if v is not None}
    if changes.get("n_dogs", 1) != 1:
        raise ValueError("n_dogs: ShepherdEnv drives one dog; use World for several")
    if not changes:
        return base
    try:
        return base.replace(**changes)
    except ScenarioError as exc:
        # Name the keyword (n_sheep), not the file field (flock.count) it maps to.
        root, bracket, rest = exc.field.partition("[")
        name = _ATTR_OF_PATH.get(root, root) + bracket + rest
        raise ScenarioError(_SOURCE, name, exc.message) from None


def true_distances(world: World) -> np.ndarray:
    """(K,) true distance from the mean of each episode's sheep to the goal (the reward's
    D_t), computed elementwise so an episode gets the same float in a batch of any size."""
    gcm = world.sheep.sum(axis=1) / world.n_sheep
    dx = gcm[:, 0] - world.scenario.goal[0]
    dy = gcm[:, 1] - world.scenario.goal[1]
    return np.sqrt(dx * dx + dy * dy)


def step_outcome(
    world: World, last_distance: np.ndarray, was_active: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """After a step of ``world``: each episode's true distance D_t, reward, terminated and
    truncated (the rules of :class:`ShepherdEnv`; an episode that was not running gets
    reward 0 and neither flag).  Shared by the single, vector and PettingZoo envs, so an
    episode scores the same floats in each."""
    sc = world.scenario
    distance = true_distances(world)
    reward = (last_distance - distance) / sc.diagonal - 1.0 / sc.max_steps
    terminated = world.success & was_active
    truncated = was_active & ~terminated & (world.steps >= sc.max_steps)
    reward = np.where(terminated, reward + 1.0, reward)
    return distance, np.where(was_active, reward, 0.0), terminated, truncated


def base_scenario(
    scenario: Scenario | str | os.PathLike[str],
    noise: float | None,
    fields: dict[str, Any],
    source: str = "ShepherdEnv",
) -> tuple[Scenario, dict[str, Any]]:
    """An env's ``scenario`` argument as a Scenario, and its keywords with ``noise``
    folded into ``actuation_noise`` (a TypeError for a bad scenario or both given)."""
    if isinstance(scenario, Scenario):
        base = scenario
    elif isinstance(scenario, str | os.PathLike):
        base = load_scenario(scenario)
    else:
        raise TypeError(
            "scenario: expected a Scenario, a preset or example name or a TOML path, "
            f"got {reprlib.repr(scenario)} ({type(scenario).__name__})"
        )
    fields = dict(fields)
    if noise is not None:
        if fields.get("actuation_noise") is not None:
            raise TypeError(f"{source}: give noise or actuation_noise, not both")
        fields["actuation_noise"] = noise
    return base, fields


class ResetNeededError(gym.error.ResetNeeded, RuntimeError):
    """``step`` with no episode running: before the first ``reset`` or after the episode
    ended.  Gymnasium's ``ResetNeeded`` (what its order-enforcing wrapper raises) and a
    ``RuntimeError`` (what this environment raised before), so either ``except`` works."""


def checked_action(action: object) -> int:
    """The action as an int, or a ``TypeError``/``ValueError`` naming what was given.

    Accepted is what ``Discrete(3)`` contains -- a Python int or NumPy integer scalar in
    0..2 -- plus 0-d and one-element 1-d integer arrays (what vectorising code and
    ``np.array([a])`` produce).  Refused: ``bool`` and NumPy bools (ints in Python, but a
    flag passed as an action is a bug, not a choice), floats even when whole (``1.0``:
    ``int()`` would truncate ``1.7`` to a valid 1 silently), strings, other shapes and
    dtypes, and integers outside 0..2.
    """
    given = f"{reprlib.repr(action)} ({type(action).__name__})"
    expected = (
        "expected 0 (drive), 1 (collect) or 2 (rest) as an int, a NumPy integer or a "
        "0-d / one-element integer array"
    )
    if isinstance(action, np.ndarray):
        if action.dtype.kind not in "iu":
            raise TypeError(f"action: {expected}, got {given} of dtype {action.dtype}")
        if action.shape not in ((), (1,)):
            raise ValueError(f"action: {expected}, got {given} of shape {action.shape}")
        value = int(action.reshape(())[()])
    elif isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
        raise TypeError(f"action: {expected}, got {given}")
    else:
        value = int(action)
    if value not in ACTIONS:
        raise ValueError(f"action: {expected}, got {given}")
    return value


class ShepherdEnv(gym.Env):
    """Shepherding as the paper's MDP (Section III), on the pymunk world.

    ## Action space
    ``Discrete(3)``: 0 drive, 1 collect (the furthest perceived sheep), 2 rest.  Accepted:
    a Python int or NumPy integer scalar in 0..2, or a 0-d / one-element integer array
    (``np.array(2)``, ``np.array([2])``).  Anything else is refused before the world
    moves, with a ``TypeError`` (bools, floats even when whole, strings, non-integer
    arrays) or a ``ValueError`` (out of range, other shapes) naming ``action``; the env
    is unchanged and can go on.  ``step`` before ``reset`` or after ``terminated`` /
    ``truncated`` raises :class:`ResetNeededError` (Gymnasium's ``ResetNeeded`` and a
    ``RuntimeError``).

    ## Observation space
    ``Box(0, 1, (2,), float32)``: distance GCM -> goal and distance furthest sheep -> GCM,
    both as the dog perceives them (perception noise applied), divided by the paddock
    diagonal.

    ## Rewards
    Per step ``-1 / max_steps`` plus the progress of the GCM towards the goal,
    ``(D_{t-1} - D_t) / diagonal``; on success a bonus of ``1``.  ``D_t`` is the *true*
    distance from the mean of the sheep positions to the goal, not the perceived one:
    the observation stays noisy (a POMDP), but a reward from the perceived distance
    would under perception noise 0.5 have a spread ~68 times the true progress.
    Summed over an episode: ``(D_0 - D_T) / diagonal - T / max_steps + 1[success]``;
    fewer steps and a GCM closer to the goal score higher, as in Eq. 14 (with the sign
    the text means).

    ## Starting state
    Sheep uniform in the scenario's spawn box, the dog at its start position; the seed
    passed to ``reset`` fixes everything (same seed, same episode).

    ## Episode end
    ``terminated`` when every sheep is within the goal radius; ``truncated`` when
    ``max_steps`` steps have been taken.  The final ``info`` holds the episode metrics.

    ## Arguments
    ``scenario``: a :class:`Scenario`, a preset or example name or a TOML path.  Every
    field of :class:`Scenario` but ``name`` is also a keyword (``n_sheep=30``,
    ``goal_radius``, ``paddock_size``, ``max_steps``, ``actuation_noise``,
    ``perception_noise``, ``goal``, ``spawn``, ``dog_start``, ``n_dogs`` (must stay 1),
    ``model=ModelParams(...)``, ``obstacles=[...]``), type-checked and validated by
    ``Scenario.replace``: a bad value is a :class:`ScenarioError` naming the keyword,
    never clamped; ``None`` keeps the scenario's value; an unknown keyword is a
    ``TypeError`` listing the accepted ones.  ``noise`` is short for
    ``actuation_noise``.  ``render_mode``: ``"rgb_array"``; ``render_size``: (w, h).

    ## Copies
    ``pickle`` and ``copy.deepcopy`` give an exact, independent copy: the state holds the
    scenario, the episode seed, the actions since ``reset`` and ``np_random``, and
    unpickling replays the episode (the simulator is deterministic, so the rebuilt
    world is bit-identical; a fingerprint checks it).  Changes made to ``env.world``
    other than through ``step`` (``set_state``, ``add_obstacle``) are not replayed, and
    unpickling such an env raises ``RuntimeError``.  The renderer is not copied; the
    copy makes its own on the first ``render``.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        scenario: Scenario | str | os.PathLike[str] = "debie2021",
        *,
        noise: float | None = None,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (640, 640),
        **scenario_fields: Any,
    ) -> None:
        self.scenario = scenario_with(*base_scenario(scenario, noise, scenario_fields))
        if self.scenario.n_dogs != 1:
            raise ValueError("ShepherdEnv drives one dog; use World for several")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: expected one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        if render_mode is not None:
            from .render import check_size

            render_size = check_size(render_size)
        self.render_size = render_size
        self.action_space = spaces.Discrete(3)
        self.observation_space = spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32)
        self.world: World | None = None
        self._renderer: Any = None
        self._last_distance = 0.0
        self._episode_over = False
        # What rebuilds the world exactly (pickling): the seed and the actions since reset.
        self._episode_seed: int | None = None
        self._actions: list[int] = []

    def _obs(self) -> np.ndarray:
        assert self.world is not None
        features = self.world.observe().features[0, 0]
        return np.clip(features, 0.0, 1.0).astype(np.float32)

    def _true_distance(self) -> float:
        """True GCM -> goal distance D_t.  The reward uses it rather than the perceived
        one: the perceived distance carries perception noise whose sd dwarfs a step's
        progress, so a noisy reward would mostly reward luck.  The agent still only sees
        the noisy observation (a POMDP); the reward is the designer's, computed from the
        state, as is the convention."""
        assert self.world is not None
        return float(true_distances(self.world)[0])

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        episode_seed = int(self.np_random.integers(0, EPISODE_SEEDS))
        self.world = World(self.scenario, [episode_seed])
        self._episode_seed, self._actions = episode_seed, []
        obs = self._obs()
        self._last_distance = self._true_distance()
        self._episode_over = False
        return obs, {"seed": episode_seed}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.world is None:
            raise ResetNeededError("step: call reset() before step()")
        if self._episode_over:
            raise ResetNeededError(
                "step: the episode has ended (terminated or truncated); call reset()"
            )
        a = checked_action(action)  # before anything changes: a refused action is a no-op
        world = self.world
        _advance(world, a)
        self._actions.append(a)
        obs = self._obs()
        distance, rewards, terms, truncs = step_outcome(
            world, np.array([self._last_distance]), np.ones(1, dtype=np.bool_)
        )
        self._last_distance = float(distance[0])
        reward, terminated, truncated = float(rewards[0]), bool(terms[0]), bool(truncs[0])
        self._episode_over = terminated or truncated
        info = {"behaviour": BEHAVIOURS[a], "steps": int(world.steps[0])}
        if terminated or truncated:
            info["metrics"] = world.metrics()[0].to_dict()
        return obs, float(reward), terminated, truncated, info

    # ------------------------------------------------------------------ pickling

    def __getstate__(self) -> dict[str, Any]:
        """Everything but the world and the renderer (pymunk spaces and pygame surfaces
        do not pickle).  The world is rebuilt from the scenario, the episode seed and the
        actions since reset; a fingerprint of its state checks the rebuild."""
        state = self.__dict__.copy()
        state["world"] = None
        state["_renderer"] = None
        state["_world_fingerprint"] = None if self.world is None else _fingerprint(self.world)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Rebuild the world at once by replaying the episode: the simulator is
        deterministic, so the replayed world is bit-identical to the pickled one, engine
        contact caches and random streams included (``np_random`` travels in the state,
        so a later ``reset()`` without a seed continues identically too)."""
        fingerprint = state.pop("_world_fingerprint", None)
        self.__dict__.update(state)
        if self._episode_seed is None:
            return
        world = World(self.scenario, [self._episode_seed])
        world.observe()  # the order of draws reset() and step() make
        for a in self._actions:
            _advance(world, a)
            world.observe()
        if fingerprint is not None and _fingerprint(world) != fingerprint:
            raise RuntimeError(
                "ShepherdEnv: replaying the episode did not reproduce the pickled world "
                "(was env.world changed other than through step(), e.g. set_state or "
                "add_obstacle?)"
            )
        self.world = world

    def render(self) -> np.ndarray | None:
        if self.render_mode is None or self.world is None:
            return None
        if self._renderer is None:
            from .render import Renderer

            self._renderer = Renderer(self.scenario, size=self.render_size)
        return self._renderer.frame(self.world, 0, policy_name="env")

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _advance(world: World, action: int) -> None:
    """One step of the dog; ``step`` and the replay of ``__setstate__`` share it so the
    replay makes exactly the calls (and random draws) the episode made."""
    world.step(Decision(behaviour=np.array([[action]], dtype=np.int64)))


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


register_env()
