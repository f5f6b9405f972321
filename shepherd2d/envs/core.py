"""What the three environments share over :class:`~shepherd2d.world.World`.

The single (Gymnasium), vector (Gymnasium ``VectorEnv``) and parallel (PettingZoo)
environments are one MDP run three ways, so everything that makes an episode is here,
once: the scenario built from the keyword arguments (:func:`env_scenario`), the episode
seeds (:data:`EPISODE_SEEDS`), the start of episodes, a step's outcome (true distance,
reward, terminated, truncated), the action checks, ``ResetNeeded``, the spaces and the
RGB-array rendering.  One scenario and one seed give the same episode, float for float,
in each environment.
"""

from __future__ import annotations

import os
import reprlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

from ..observation import (
    COLLECT,
    DRIVE,
    REST,
    RICH_FEATURES,
    Decision,
    Observation,
    flock_feature_names,
    flock_features,
    parametric_behaviour,
    parametric_decision,
    rich_features,
    velocity_behaviour,
    velocity_decision,
)
from ..observation import collect_rank as collect_rank  # re-exported: the envs' mapping
from ..scenario import SCENARIO_KEYWORDS, Scenario, ScenarioError, load_scenario
from ..scenario.fields import MAX_STEPS, keyword_of, read_keywords
from ..world import World

ACTIONS = (DRIVE, COLLECT, REST)
"""The codes of ``Discrete(3)``: 0 drive, 1 collect, 2 rest."""
EPISODE_SEEDS = 2**63 - 1
"""Every env draws its episodes' seeds from its generator below this, so the single,
vector and PettingZoo envs give one seed the same episode."""


class ResetNeededError(gym.error.ResetNeeded, RuntimeError):
    """``step`` with no episode running: before the first ``reset`` or after the episode
    ended.  Gymnasium's ``ResetNeeded`` (what its order-enforcing wrapper raises) and a
    ``RuntimeError`` (what the environments raised before), so either ``except`` works."""


# ---------------------------------------------------------------------- RL options

REWARDS = ("paper", "shaped")
"""``reward=``: the paper's (default) or that plus a potential-based shaping term."""
OBSERVATIONS = ("paper", "rich", "flock")
"""``observation=``: the paper's two features (default), :data:`RICH_FEATURES`, or the
flock's picture :func:`~shepherd2d.observation.flock_features`."""
ACTION_MODES = ("select", "parametric", "velocity")
"""``action=``: the paper's choice of behaviour (default, ``Discrete(3)``), a behaviour
with its parameters (``Box(-1, 1, (5,))``), or the dog's velocity (``Box(-1, 1, (2,))``)."""
PARAMETRIC_ENTRIES = ("score drive", "score collect", "score rest", "drive angle", "collect choice")
"""What each entry of a ``"parametric"`` action is (:func:`parametric_decision`)."""
VELOCITY_ENTRIES = ("velocity x", "velocity y")
"""What each entry of a ``"velocity"`` action is (:func:`velocity_decision`)."""
OPTION_KEYWORDS = ("reward", "observation", "action", "decision_interval")
"""The env keywords an RL user may set; all off by default (the paper's MDP)."""
PARALLEL_REFUSED = ("reward", "decision_interval")
"""The options the PettingZoo env refuses (it takes ``observation`` and ``action``)."""
SHAPING_SCALE = 10.0
"""The weight of the shaping potential: ``Phi(s) = -SHAPING_SCALE * (route(GCM) +
excess(s)) / diagonal`` (see :func:`potentials`)."""


@dataclass(frozen=True)
class EnvOptions:
    """The env options an RL user may set (:data:`OPTION_KEYWORDS`); the defaults are the
    paper's MDP, and an env built with them steps exactly as before they existed."""

    reward: str = "paper"
    """``"paper"``: ``(D_{t-1} - D_t) / diagonal - 1 / max_steps``, ``+1`` on success.
    ``"shaped"``: that plus ``Phi(s_t) - Phi(s_{t-1})`` (:func:`potentials`), with
    ``Phi = 0`` in the terminal (success) state, so an episode's undiscounted return
    changes only by ``-Phi(s_0)``, a number fixed by the start: the same policies are
    optimal (Ng, Harada and Russell 1999, with discount 1)."""
    observation: str = "paper"
    """``"paper"``: ``Box(0, 1, (2,))``; ``"rich"``: ``Box(0, 1, (8,))``,
    :data:`RICH_FEATURES`; ``"flock"``: ``Box(-1, 1, (F,))``, the columns of
    :func:`~shepherd2d.observation.flock_feature_names` (F = 9 + 2 FLOCK_SHEEP +
    2 (M - 1) with M dogs)."""
    decision_interval: int = 1
    """World steps per env step: the chosen action is held for this many steps (fewer
    when the episode ends first), the rewards of those steps summed."""
    action: str = "select"
    """``"select"``: ``Discrete(3)``, the paper's; ``"parametric"``: ``Box(-1, 1, (5,))``
    (:func:`parametric_decision`); ``"velocity"``: ``Box(-1, 1, (2,))``
    (:func:`velocity_decision`)."""

    @property
    def paper(self) -> bool:
        return self == PAPER_OPTIONS

    def to_dict(self) -> dict[str, Any]:
        return {
            "reward": self.reward,
            "observation": self.observation,
            "decision_interval": self.decision_interval,
            "action": self.action,
        }


PAPER_OPTIONS = EnvOptions()
"""The paper's MDP: every option off."""


def env_options(
    owner: str,
    reward: Any = "paper",
    observation: Any = "paper",
    decision_interval: Any = 1,
    action: Any = "select",
) -> EnvOptions:
    """The RL options an env was given, checked: a bad value is a :class:`ScenarioError`
    from ``owner`` naming the keyword (never clamped)."""
    interval = decision_interval
    for name, value, allowed in (
        ("reward", reward, REWARDS),
        ("observation", observation, OBSERVATIONS),
        ("action", action, ACTION_MODES),
    ):
        if not isinstance(value, str) or value not in allowed:
            choices = " or ".join(repr(a) for a in allowed)
            given = f"{reprlib.repr(value)} ({type(value).__name__})"
            raise ScenarioError(owner, name, f"expected {choices}, got {given}")
    if isinstance(interval, bool) or not isinstance(interval, int | np.integer):
        given = f"{reprlib.repr(interval)} ({type(interval).__name__})"
        raise ScenarioError(owner, "decision_interval", f"expected an integer, got {given}")
    if not 1 <= interval <= MAX_STEPS:
        raise ScenarioError(
            owner, "decision_interval", f"must lie in [1, {MAX_STEPS}], got {int(interval)}"
        )
    return EnvOptions(reward, observation, int(interval), action)


# ---------------------------------------------------------------------- the scenario


def base_scenario(
    scenario: Scenario | str | os.PathLike[str],
    noise: float | None,
    keywords: Mapping[str, Any],
    owner: str,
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
    fields = dict(keywords)
    if noise is not None:
        if fields.get("actuation_noise") is not None:
            raise TypeError(f"{owner}: give noise or actuation_noise, not both")
        fields["actuation_noise"] = noise
    return base, fields


def env_scenario(
    owner: str,
    scenario: Scenario | str | os.PathLike[str],
    *,
    noise: float | None,
    keywords: Mapping[str, Any],
    own_keywords: Sequence[str],
    n_dogs: int | None = None,
) -> Scenario:
    """The scenario an env of class ``owner`` runs: ``scenario`` with its scenario
    keywords applied (``None`` keeps the scenario's value).

    An unknown keyword is a ``TypeError`` listing the accepted ones (``own_keywords``,
    the env's own parameters, then the scenario keywords it takes); a bad value is a
    :class:`ScenarioError` from ``owner`` naming the keyword.  ``n_dogs=None``: a one-dog
    env, whose ``n_dogs`` keyword must stay 1; otherwise the env's own ``n_dogs`` dogs,
    side by side unless ``dog_start`` is given.
    """
    base, fields = base_scenario(scenario, noise, keywords, owner)
    scenario_keywords = [k for k in SCENARIO_KEYWORDS if n_dogs is None or k != "n_dogs"]
    unknown = sorted(set(fields) - set(scenario_keywords))
    if unknown:
        accepted = ", ".join([*own_keywords, *scenario_keywords])
        raise TypeError(
            f"{owner}: unexpected keyword argument(s) {', '.join(unknown)}; accepted: {accepted}"
        )
    changes = read_keywords({k: v for k, v in fields.items() if v is not None}, source=owner)
    if n_dogs is None:
        if changes.get("n_dogs", 1) != 1:
            raise ValueError(f"n_dogs: {owner} drives one dog; use World for several")
        out = _replaced(owner, base, changes)
        if out.n_dogs != 1:
            raise ValueError(f"{owner} drives one dog; use World for several")
        return out
    starts = changes.pop("dog_start", None)
    out = _replaced(owner, base, changes)
    if starts is None:
        return _named(owner, lambda: out.with_dogs(n_dogs))
    return _replaced(owner, out, {"n_dogs": n_dogs, "dog_start": starts})


def _replaced(owner: str, base: Scenario, changes: dict[str, Any]) -> Scenario:
    """``base.replace(**changes)`` (``base`` itself when nothing changes)."""
    if not changes:
        return base
    return _named(owner, lambda: base.replace(**changes))


def _named(owner: str, build: Callable[[], Scenario]) -> Scenario:
    """``build()``, its ScenarioError from ``owner`` naming the keyword (``n_sheep``), not
    the file field (``flock.count``) it maps to."""
    try:
        return build()
    except ScenarioError as exc:
        raise ScenarioError(owner, keyword_of(exc.field), exc.message) from None


# ---------------------------------------------------------------------- spaces and actions


def action_entries(action: str) -> tuple[str, ...]:
    """What each entry of a Box action of mode ``action`` is."""
    return PARAMETRIC_ENTRIES if action == "parametric" else VELOCITY_ENTRIES


def dog_action_space(action: str = "select") -> spaces.Discrete | spaces.Box:
    """One dog's action: ``Discrete(3)``, 0 drive, 1 collect, 2 rest; with
    ``action="parametric"`` ``Box(-1, 1, (5,), float32)`` (:data:`PARAMETRIC_ENTRIES`),
    with ``action="velocity"`` ``Box(-1, 1, (2,), float32)`` (:data:`VELOCITY_ENTRIES`)."""
    if action == "select":
        return spaces.Discrete(len(ACTIONS))
    return spaces.Box(-1.0, 1.0, shape=(len(action_entries(action)),), dtype=np.float32)


def dog_observation_space(observation: str = "paper", n_dogs: int = 1) -> spaces.Box:
    """One dog's view: ``Box(0, 1, (2,), float32)``; with ``observation="rich"``
    ``Box(0, 1, (8,), float32)`` (:data:`RICH_FEATURES`); with ``observation="flock"``
    ``Box(-1, 1, (F,), float32)``, F = ``len(flock_feature_names(n_dogs))`` = 9 +
    2 FLOCK_SHEEP + 2 (n_dogs - 1)."""
    if observation == "flock":
        size = len(flock_feature_names(n_dogs))
        return spaces.Box(-1.0, 1.0, shape=(size,), dtype=np.float32)
    size = 2 if observation == "paper" else len(RICH_FEATURES)
    return spaces.Box(0.0, 1.0, shape=(size,), dtype=np.float32)


def as_observation(features: np.ndarray, low: float = 0.0) -> np.ndarray:
    """Features as the observation spaces hold them: clipped to [low, 1], float32."""
    return np.clip(features, low, 1.0).astype(np.float32)


def observed_features(observation: str, seen: Observation) -> np.ndarray:
    """(K, M, F) every dog's observation of mode ``observation`` (``"paper"`` here is each
    dog's own two distances, :attr:`Observation.features`), as its space holds it."""
    if observation == "flock":
        return as_observation(flock_features(seen), low=-1.0)
    if observation == "rich":
        return as_observation(rich_features(seen))
    return as_observation(seen.features)


def shown(value: object) -> str:
    """How an error message shows what it was given: a short repr on one line (NumPy
    breaks a long array's repr into lines) and the type."""
    return f"{' '.join(reprlib.repr(value).split())} ({type(value).__name__})"


def checked_action(action: object, name: str = "action") -> int:
    """The action as an int, or a ``TypeError``/``ValueError`` naming ``name``.

    Accepted is what ``Discrete(3)`` contains -- a Python int or NumPy integer scalar in
    0..2 -- plus 0-d and one-element 1-d integer arrays (what vectorising code and
    ``np.array([a])`` produce).  Refused: ``bool`` and NumPy bools (ints in Python, but a
    flag passed as an action is a bug, not a choice), floats even when whole (``1.0``:
    ``int()`` would truncate ``1.7`` to a valid 1 silently), strings, other shapes and
    dtypes, and integers outside 0..2.
    """
    given = shown(action)
    expected = (
        "expected 0 (drive), 1 (collect) or 2 (rest) as an int, a NumPy integer or a "
        "0-d / one-element integer array"
    )
    if isinstance(action, np.ndarray):
        if action.dtype.kind not in "iu":
            raise TypeError(f"{name}: {expected}, got {given} of dtype {action.dtype}")
        if action.shape not in ((), (1,)):
            raise ValueError(f"{name}: {expected}, got {given} of shape {action.shape}")
        value = int(action.reshape(())[()])
    elif isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
        raise TypeError(f"{name}: {expected}, got {given}")
    else:
        value = int(action)
    if value not in ACTIONS:
        raise ValueError(f"{name}: {expected}, got {given}")
    return value


def checked_actions(actions: object, count: int) -> np.ndarray:
    """``(K,)`` int64 actions, or a TypeError/ValueError naming what was wrong (the rules
    of :func:`checked_action`, for a batch)."""
    array = np.asarray(actions)
    if array.dtype.kind not in "iu":
        raise TypeError(
            f"actions: expected {count} integers 0 (drive), 1 (collect) or 2 (rest), "
            f"got dtype {array.dtype}"
        )
    if array.shape != (count,):
        raise ValueError(f"actions: expected shape ({count},), got {array.shape}")
    if array.size and (array.min() < 0 or array.max() > 2):
        bad = int(np.flatnonzero((array < 0) | (array > 2))[0])
        raise ValueError(f"actions[{bad}]: {array[bad]} is not 0, 1 or 2")
    return np.ascontiguousarray(array, dtype=np.int64)


def _box_expected(action: str, count: int | None) -> str:
    entries = action_entries(action)
    floats = f"{len(entries)} floats in [-1, 1] ({', '.join(entries)})"
    if count is None:
        return f"expected {floats} as a float array or a list of floats"
    return f"expected a ({count}, {len(entries)}) float array, a row of {floats} per episode"


def _float_array(
    value: object,
    name: str,
    expected: str,
    shape: tuple[int, ...],
    wrong_shape: Callable[[tuple[int, ...]], str],
) -> np.ndarray:
    """``value`` as a float array of ``shape``: a NumPy float array (any float dtype) or a
    list/tuple (nested for a batch) of Python or NumPy floats.  A TypeError naming
    ``name`` for anything else (ints, bools, strings, other dtypes: a Box holds floats),
    a ValueError ``wrong_shape(the shape found)`` for another shape."""
    given = shown(value)
    if isinstance(value, np.ndarray):
        if value.dtype.kind != "f":
            raise TypeError(f"{name}: {expected}, got {given} of dtype {value.dtype}")
        array = value
    elif isinstance(value, list | tuple):
        try:
            items = np.array(value, dtype=object)
        except ValueError:  # nested arrays NumPy cannot even lay out
            raise ValueError(f"{name}: {expected}, got {given}, a ragged sequence") from None
        if items.shape != shape:  # ragged or nested otherwise: the shape is what is wrong
            raise ValueError(wrong_shape(items.shape))
        for item in items.ravel().tolist():
            if isinstance(item, bool | np.bool_) or not isinstance(item, float | np.floating):
                raise TypeError(f"{name}: {expected}, got {given} holding {shown(item)}")
        array = items.astype(np.float64)
    else:
        raise TypeError(f"{name}: {expected}, got {given}")
    if array.shape != shape:
        raise ValueError(wrong_shape(array.shape))
    return array


def _refuse_outside_box(values: np.ndarray, names: Callable[[int], str], action: str) -> None:
    """A ValueError naming the first row (``names(row)``) and entry of ``values`` (R, n)
    that is not a number in [-1, 1] (NaN and infinities included), checked in the dtype
    it was given in (so nothing is rounded into the box)."""
    inside = np.isfinite(values) & (values >= -1.0) & (values <= 1.0)
    if not inside.all():
        row, i = (int(v) for v in np.argwhere(~inside)[0])
        raise ValueError(
            f"{names(row)}: entry {i} ({action_entries(action)[i]}) is "
            f"{values[row, i]!s}, not a number in [-1, 1]"
        )


def checked_box_action(action: object, mode: str, name: str = "action") -> np.ndarray:
    """A ``"parametric"`` or ``"velocity"`` action (``mode``) as an (n,) float64 array (a
    copy), or a ``TypeError``/``ValueError`` naming ``name``: what ``Box(-1, 1, (n,))``
    contains, as a NumPy float array of any float dtype or a list/tuple of floats.
    Refused: ints and bools (a Box holds floats; an int is most likely a ``Discrete``
    action given to the wrong env), strings and other types, other shapes, and entries
    that are NaN, infinite or outside [-1, 1] (never clipped)."""
    expected = _box_expected(mode, None)
    given = shown(action)
    size = len(action_entries(mode))
    array = _float_array(
        action,
        name,
        expected,
        (size,),
        lambda shape: f"{name}: {expected}, got {given} of shape {shape}",
    )
    _refuse_outside_box(array[None, :], lambda _: name, mode)
    return np.array(array, dtype=np.float64)


def checked_box_actions(actions: object, count: int, mode: str) -> np.ndarray:
    """``(count, n)`` float64 actions of a Box ``mode`` (a copy), or a TypeError /
    ValueError naming ``actions`` (or ``actions[i]``, the first bad row): the rules of
    :func:`checked_box_action`, for a batch."""
    expected = _box_expected(mode, count)
    size = len(action_entries(mode))
    array = _float_array(
        actions,
        "actions",
        expected,
        (count, size),
        lambda shape: f"actions: expected shape ({count}, {size}), got {shape}",
    )
    _refuse_outside_box(array, lambda row: f"actions[{row}]", mode)
    return np.array(array, dtype=np.float64)


def checked_dog_action(mode: str, action: object, name: str = "action") -> int | np.ndarray:
    """One dog's action of mode ``mode``, checked: an int for ``"select"``
    (:func:`checked_action`), else an (n,) float64 array (:func:`checked_box_action`)."""
    if mode == "select":
        return checked_action(action, name)
    return checked_box_action(action, mode, name)


def checked_batch(mode: str, actions: object, count: int) -> np.ndarray:
    """A batch of ``count`` actions of mode ``mode``, checked: (count,) int64 for
    ``"select"`` (:func:`checked_actions`), else (count, n) float64."""
    if mode == "select":
        return checked_actions(actions, count)
    return checked_box_actions(actions, count, mode)


# ---------------------------------------------------------------------- actions -> decisions
# (collect_rank, parametric_decision, velocity_decision: in shepherd2d.observation)


def counted_behaviour(mode: str, actions: np.ndarray) -> np.ndarray:
    """(K, M) the behaviour codes checked actions (K, M[, n]) of mode ``mode`` are
    counted as (``info["behaviour"]``, the episode's drive / collect / rest counts)."""
    if mode == "parametric":
        return parametric_behaviour(actions)
    if mode == "velocity":
        return velocity_behaviour(actions)
    return actions


def mode_decision(mode: str, actions: np.ndarray, world: World) -> Decision:
    """The decision checked actions (K, M[, n]) of mode ``mode`` give the world at its
    present step (a parametric collect choice reads the present perception)."""
    if mode == "parametric":
        return parametric_decision(actions, world.observe())
    if mode == "velocity":
        return velocity_decision(actions)
    return Decision(behaviour=actions)


# ---------------------------------------------------------------------- episodes


def seeded(generator: np.random.Generator | None, seed: int | None) -> np.random.Generator:
    """The generator to draw the next episode seed from (Gymnasium's convention): a new
    one from ``seed`` when it is given or there is none yet, else ``generator``."""
    if seed is not None or generator is None:
        return seeding.np_random(seed)[0]
    return generator


def episode_seed(generator: np.random.Generator) -> int:
    """The next episode's seed, drawn from an env's generator."""
    return int(generator.integers(0, EPISODE_SEEDS))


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
    truncated (an episode that was not running gets reward 0 and neither flag)."""
    sc = world.scenario
    distance = true_distances(world)
    reward = (last_distance - distance) / sc.diagonal - 1.0 / sc.max_steps
    terminated = world.success & was_active
    truncated = was_active & ~terminated & (world.steps >= sc.max_steps)
    reward = np.where(terminated, reward + 1.0, reward)
    return distance, np.where(was_active, reward, 0.0), terminated, truncated


def potentials(world: World) -> np.ndarray:
    """(K,) the shaping potential of each episode's true state (``reward="shaped"``):

    ``Phi = -SHAPING_SCALE * (route(GCM) + excess) / diagonal``

    with ``route(GCM)`` the route length from the true GCM to the goal (the straight
    distance in open ground) and ``excess = max(0, max_i |sheep_i - GCM| - f_N)`` how far
    the furthest sheep lies beyond Strombom's clustering radius.  Both fall as the flock
    is gathered and brought home, so collecting a straggler is paid when it is done, not
    only at the end of the episode."""
    sc = world.scenario
    sheep = world.sheep
    gcm = sheep.sum(axis=1) / world.n_sheep
    if world.route.cells == 0:
        route = true_distances(world)
    else:
        route = np.array([world.route_goal(x, y) for x, y in gcm])
    rel = sheep - gcm[:, None, :]
    far = np.sqrt(rel[..., 0] * rel[..., 0] + rel[..., 1] * rel[..., 1]).max(axis=1)
    excess = np.maximum(far - sc.f_n, 0.0)
    return -SHAPING_SCALE * (route + excess) / sc.diagonal


class EpisodeCore:
    """The episodes of an env, over one batched world: ``world`` (None before the first
    ``reset``) and each episode's last true distance, from which rewards are scored.

    A base of all three environments; ``scenario`` (and ``options``, when not the
    paper's) is set by their constructors.
    """

    scenario: Scenario
    options: EnvOptions = PAPER_OPTIONS
    world: World | None = None
    _last_distance: np.ndarray
    _last_potential: np.ndarray | None = None

    def _start_episodes(self, seeds: Sequence[int]) -> World:
        """A new world running one episode per seed."""
        world = World(self.scenario, list(seeds))
        self.world = world
        self._last_distance = true_distances(world)
        if self.options.reward == "shaped":
            self._last_potential = potentials(world)
        return world

    def _restarted(self, which: np.ndarray) -> None:
        """The scoring state of episodes ``which`` after the world restarted them."""
        assert self.world is not None
        self._last_distance[which] = true_distances(self.world)[which]
        if self._last_potential is not None:
            self._last_potential[which] = potentials(self.world)[which]

    def _features(self) -> np.ndarray:
        """(K, F) the first dog's observation in every episode (the option's features)."""
        assert self.world is not None
        return observed_features(self.options.observation, self.world.observe())[:, 0]

    def _decision(self, actions: np.ndarray) -> Decision:
        """The world's decision at its present step for checked actions (K, M[, n]) of
        the env's action mode (:func:`mode_decision`)."""
        assert self.world is not None
        return mode_decision(self.options.action, actions, self.world)

    def _hold(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step the world under ``actions`` (checked, one per episode and dog: (K, M)
        codes or (K, M, n) Box actions) for ``decision_interval`` world steps or until no
        episode that was running still runs: the summed rewards, whether each episode
        terminated or was truncated in that time, and which episodes were running at the
        start.  The action is held; its decision is made anew at each world step from
        it (:meth:`_decision`: a collect choice is a rank among the present furthest
        sheep, as a held collect fetches the present furthest one).  With the defaults
        this is one world step and its :meth:`_outcome`, exactly.

        The shaping term (``reward="shaped"``) is scored once, at the end: the held
        steps' terms ``Phi(s_{t+1}) - Phi(s_t)`` sum to ``Phi(s_end) - Phi(s_start)``."""
        world = self._running_world()
        started = world.active.copy()
        world.step(self._decision(actions))
        reward, terminated, truncated = self._outcome(started)
        for _ in range(1, self.options.decision_interval):
            running = world.active.copy()
            if not running.any():
                break
            world.step(self._decision(actions))
            r, te, tr = self._outcome(running)
            reward = reward + r
            terminated |= te
            truncated |= tr
        if self._last_potential is not None:
            # Phi of a terminal (success) state is 0: the shaping cannot change which
            # policies are optimal (see EnvOptions.reward).
            potential = np.where(terminated, 0.0, potentials(world))
            reward = reward + np.where(started, potential - self._last_potential, 0.0)
            self._last_potential = np.where(started, potential, self._last_potential)
        return reward, terminated, truncated, started

    def _running_world(self, *, ended: bool = False) -> World:
        """The world to step, or :class:`ResetNeededError` when no episode runs (before
        the first ``reset``, or ``ended``)."""
        if self.world is None:
            raise ResetNeededError("step: call reset() before step()")
        if ended:
            raise ResetNeededError(
                "step: the episode has ended (terminated or truncated); call reset()"
            )
        return self.world

    def _outcome(self, was_active: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reward, terminated and truncated of every episode after a step of the world
        (:func:`step_outcome`); the distances are kept for the next step."""
        assert self.world is not None
        distance, reward, terminated, truncated = step_outcome(
            self.world, self._last_distance, was_active
        )
        self._last_distance = distance
        return reward, terminated, truncated


# ---------------------------------------------------------------------- copies


def world_fingerprint(world: World) -> str:
    """Digest of a world's state: positions, headings, random streams, counters, obstacles
    (what a replayed copy must reproduce)."""
    import hashlib

    digest = hashlib.sha256()
    for array in (world.pos, world.heading, world.rng, world.steps, world.counts, world.path):
        digest.update(np.ascontiguousarray(array).tobytes())
    seen = world.last_observation
    if seen is not None:
        digest.update(np.ascontiguousarray(seen.perceived).tobytes())
    digest.update(repr((world.t, world.obstacles, None if seen is None else seen.step)).encode())
    return digest.hexdigest()


class CopiedEpisodes:
    """``pickle`` and ``copy.deepcopy`` of an env over a world (the vector and PettingZoo
    envs; the single env has its own, older twin): the world travels as an exact snapshot
    where snapshots run (:func:`shepherd2d.snapshot.snapshot_support`), else the copy is
    rebuilt by replaying the env's calls since its last ``reset`` (its own fields as they
    were before that reset, the reset's arguments, each step's actions), checked against
    a fingerprint of the world.  The renderer is never copied.

    An env calls :meth:`_journal_reset` at the start of ``reset`` and
    :meth:`_journal_step` once a step's actions were accepted."""

    world: World | None
    _journal: dict[str, Any] | None = None

    def _journal_reset(self, **arguments: Any) -> None:
        import copy

        before = {k: v for k, v in self.__dict__.items() if k not in _NOT_JOURNALLED}
        self._journal = {"before": copy.deepcopy(before), "reset": arguments, "steps": []}

    def _journal_step(self, actions: Any) -> None:
        import copy

        if self._journal is not None:
            self._journal["steps"].append(copy.deepcopy(actions))

    def __getstate__(self) -> dict[str, Any]:
        from ..snapshot import snapshot_support

        state = self.__dict__.copy()
        world = state.get("world")
        state["world"], state["_renderer"] = None, None
        if world is not None:
            if snapshot_support()[0]:
                state["_world_copy"] = (list(world.seeds), world.snapshot())
                state["_journal"] = None  # the snapshot says it all
            else:
                state["_world_fingerprint"] = world_fingerprint(world)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        import copy

        world_copy = state.pop("_world_copy", None)
        fingerprint = state.pop("_world_fingerprint", None)
        self.__dict__.update(state)
        if world_copy is not None:
            seeds, snapshot = world_copy
            world = World(self.scenario, seeds)  # type: ignore[attr-defined]
            world.restore(snapshot)
            self.world = world
        elif fingerprint is not None:
            journal, final = self._journal, dict(self.__dict__)
            if journal is None:
                raise RuntimeError(f"{type(self).__name__}: nothing to rebuild the world from")
            self.__dict__.update(copy.deepcopy(journal["before"]))
            self.reset(**journal["reset"])  # type: ignore[attr-defined]
            for actions in journal["steps"]:
                self.step(actions)  # type: ignore[attr-defined]
            if world_fingerprint(self.world) != fingerprint:  # type: ignore[arg-type]
                raise RuntimeError(
                    f"{type(self).__name__}: replaying the episodes did not reproduce the "
                    "pickled world (was env.world changed other than through step()?)"
                )
            world = self.world
            self.__dict__.update(final)
            self.world = world


_NOT_JOURNALLED = frozenset({"world", "_renderer", "_journal"})


# ---------------------------------------------------------------------- rendering

RENDER_MODES = ["rgb_array"]
"""What ``render_mode`` may be: ``render()`` returns an ``(H, W, 3)`` uint8 frame."""


class RgbArrayRendering:
    """``render()`` and ``close()`` of an env that draws episode 0 of its world: a
    renderer made on the first ``render`` (never copied with the env), sized
    ``render_size``."""

    scenario: Scenario
    world: World | None
    render_mode: str | None
    render_size: tuple[int, int]
    _renderer: Any = None
    _frame_label = "env"
    """What the frame's caption calls the policy."""

    def _set_rendering(self, render_mode: str | None, render_size: tuple[int, int]) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode: expected one of {RENDER_MODES}")
        self.render_mode = render_mode
        if render_mode is not None:
            from ..render import check_size

            render_size = check_size(render_size)
        self.render_size = render_size
        self._renderer = None

    def render(self) -> np.ndarray | None:
        if self.render_mode is None or self.world is None:
            return None
        if self._renderer is None:
            from ..render import Renderer

            self._renderer = Renderer(self.scenario, size=self.render_size)
        return self._renderer.frame(self.world, 0, policy_name=self._frame_label)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
