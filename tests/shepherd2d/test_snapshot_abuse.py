"""A snapshot is plain data a caller can edit and a file can carry: a restore checks every
index, count and number it would write before it writes anything, and refuses in one line
(a ValueError naming what is wrong), leaving the world exactly as it was.

Each test is a class of damage, tried on several fields or values."""

from __future__ import annotations

import dataclasses

import numpy as np
import pymunk
import pytest

from policies import StrombomPolicy
from shepherd2d._engine import layout, support
from shepherd2d._engine.state import EngineState
from shepherd2d.obstacles import CircleObstacle
from shepherd2d.scenario import load_scenario, strombom2014
from shepherd2d.snapshot import EPISODE_ARRAYS, snapshot_support
from shepherd2d.world import World

SUPPORT = snapshot_support()
pytestmark = pytest.mark.skipif(
    not SUPPORT[0] and pymunk.version not in support.verified("snapshots"), reason=SUPPORT[1]
)
STROMBOM = StrombomPolicy()


def crowded(steps: int = 120, seeds=(0, 1, 2, 3), scenario=None) -> World:
    """A world whose spaces hold contacts (arbiters) after ``steps`` noisy steps: 40 sheep
    in Strombom's 150 m paddock press on each other."""
    default = strombom2014().replace(n_sheep=40, actuation_noise=0.3)
    world = World(scenario or default, list(seeds))
    for _ in range(steps):
        world.step(STROMBOM(world.observe()))
    return world


def fingerprint(world: World) -> tuple:
    """Everything a refused restore must leave as it was."""
    arrays = tuple(getattr(world, name).tobytes() for name in EPISODE_ARRAYS)
    return arrays, world.t, tuple(world.seeds), world.scenario, tuple(world.obstacles)


def with_engine(snap, k: int, data: np.ndarray):
    """``snap`` with episode ``k``'s engine words replaced by ``data``."""
    engines = list(snap.engines)
    engines[k] = EngineState(data, engines[k].settings)
    return dataclasses.replace(snap, engines=tuple(engines))


def refused(world: World, snap, match: str, into=None) -> None:
    before = fingerprint(world)
    with pytest.raises(ValueError, match=match) as caught:
        world.restore(snap, into=into)
    assert "\n" not in str(caught.value)
    assert fingerprint(world) == before


def section_start(data: np.ndarray, section: int) -> int:
    """Where section ``section`` (0 scalars .. 9 contacts) of a packed state begins."""
    n_b, n_n, n_p, n_a = (int(v) for v in data[layout.H_BODIES : layout.H_ARBITERS + 1])
    sizes = [
        layout.N_SCALARS,
        n_b * layout.BODY_WORDS,
        n_n * layout.NODE_COLUMNS,
        n_n * layout.BOX_COLUMNS,
        n_p * layout.PAIR_COLUMNS,
        n_n + 1 + n_p,
        n_n + 1 + n_p,
        n_a * layout.ARBITER_COLUMNS,
        n_a * layout.ARBITER_WORDS,
    ]
    return layout.HEADER + sum(sizes[:section])


def with_arbiters(world: World) -> tuple:
    """A snapshot of the world and an episode whose engine state holds arbiters."""
    snap = world.snapshot()
    for k, engine in enumerate(snap.engines):
        if engine.data[layout.H_ARBITERS] > 0 and engine.data[layout.H_CONTACTS] > 0:
            return snap, k
    pytest.fail("no episode made contacts")


ENGINE_EDITS = {
    "a leaf's shape": (2, lambda d, n: _leaf(d, n), layout.NODE_SHAPE, lambda v: v + 1000),
    "a leaf's shape, duplicated": (2, lambda d, n: _leaf(d, n), layout.NODE_SHAPE, lambda v: 0),
    "a node's parent": (2, lambda d, n: 1, layout.NODE_PARENT, lambda v: 10**6),
    "a node's parent, a cycle": (2, lambda d, n: 0, layout.NODE_PARENT, lambda v: 1),
    "an inner node's child": (2, lambda d, n: _inner(d, n), layout.NODE_A, lambda v: -7),
    "a leaf's place": (2, lambda d, n: _leaf(d, n), layout.NODE_PLACE, lambda v: 99999),
    "an arbiter's shape": (7, lambda d, n: 0, layout.ARB_SHAPE_A, lambda v: 10**5),
    "an arbiter's contact row": (7, lambda d, n: 0, layout.ARB_FIRST_CONTACT, lambda v: v + 50),
    "an arbiter's count": (7, lambda d, n: 0, layout.ARB_COUNT, lambda v: 64),
    "an arbiter's solved place": (7, lambda d, n: 0, layout.ARB_PLACE, lambda v: 1000),
}


def _leaf(data: np.ndarray, n_cols: int) -> int:
    nodes = data[section_start(data, 2) : section_start(data, 3)].reshape(-1, n_cols)
    return int(np.flatnonzero(nodes[:, layout.NODE_SHAPE] >= 0)[-1])


def _inner(data: np.ndarray, n_cols: int) -> int:
    nodes = data[section_start(data, 2) : section_start(data, 3)].reshape(-1, n_cols)
    return int(np.flatnonzero(nodes[:, layout.NODE_SHAPE] == -1)[0])


@pytest.mark.parametrize("edit", sorted(ENGINE_EDITS))
def test_an_edited_engine_index_is_refused(edit):
    world = crowded()
    snap, k = with_arbiters(world)
    section, pick_row, column, change = ENGINE_EDITS[edit]
    width = layout.NODE_COLUMNS if section == 2 else layout.ARBITER_COLUMNS
    data = snap.engines[k].data.copy()
    at = section_start(data, section) + pick_row(data, width) * width + column
    data[at] = change(int(data[at]))
    refused(world, with_engine(snap, k, data), "its engine state is damaged")
    one = world.snapshot([k])  # the same damage branched into another slot
    refused(world, with_engine(one, 0, data), "damaged", into=[(k + 1) % 4, k])


@pytest.mark.parametrize(
    "where", ["root", "scalar flags", "header count", "truncated", "extended", "format"]
)
def test_an_edited_engine_header_or_scalar_is_refused(where):
    world = crowded()
    snap, k = with_arbiters(world)
    data = snap.engines[k].data.copy()
    scalars = layout.HEADER
    if where == "root":
        data[scalars + layout.SC_DYN_ROOT] = int(data[layout.H_NODES]) + 5
    elif where == "scalar flags":
        data[scalars + layout.SC_STATIC_FLAGS] = 1 << 40
    elif where == "header count":
        data[layout.H_PAIRS] += 1
    elif where == "truncated":
        data = data[:-3]
    elif where == "extended":
        data = np.concatenate([data, np.zeros(4, dtype=np.int64)])
    else:
        data[layout.H_FORMAT] = 99
    refused(world, with_engine(snap, k, data), "its engine state")


def test_a_number_that_is_not_finite_is_refused_wherever_it_sits():
    world = crowded()
    snap, k = with_arbiters(world)
    nan = np.array([np.nan]).view(np.int64)[0]
    for section in (1, 3, 8, 9):  # bodies, boxes, arbiter words, contacts
        data = snap.engines[k].data.copy()
        data[section_start(data, section)] = nan
        refused(world, with_engine(snap, k, data), "not finite")
    for name, value in (("pos", np.inf), ("heading", np.nan), ("path", np.nan), ("_gcm", -np.inf)):
        packed = snap.packed.copy()
        arrays = dataclasses.replace(snap, packed=packed).arrays
        arrays[name].reshape(len(snap), -1)[0, 0] = value
        refused(world, dataclasses.replace(snap, packed=packed), f"snapshot's {name}")


@pytest.mark.parametrize(
    ("name", "value", "match"),
    [
        ("_furthest", 40, "_furthest names a sheep"),
        ("_furthest", -1, "_furthest names a sheep"),
        ("behaviour", 7, "behaviour holds a value"),
        ("last_behaviour", -2, "last_behaviour holds a value"),
        ("counts", -1, "counts holds a value"),
        ("steps", 10**6, "steps reach"),
        ("_d_far_gcm", -3.0, "negative distance"),
    ],
)
def test_an_edited_world_array_is_refused(name, value, match):
    world = crowded()
    snap = world.snapshot()
    packed = snap.packed.copy()
    view = dataclasses.replace(snap, packed=packed).arrays[name]
    view.reshape(len(snap), -1)[1, 0] = value
    refused(world, dataclasses.replace(snap, packed=packed), match)


def test_a_flag_that_is_neither_true_nor_false_is_refused():
    world = crowded()
    snap = world.snapshot()
    packed = snap.packed.copy()
    offset = next(row[3] for row in snap.layout if row[0] == "success")
    packed[2, offset] = 7
    refused(world, dataclasses.replace(snap, packed=packed), "neither true nor false")


def test_an_episode_running_past_its_end_is_refused():
    world = crowded()
    snap = world.snapshot()
    packed = snap.packed.copy()
    dataclasses.replace(snap, packed=packed).arrays["success"][0] = True  # but still active
    refused(world, dataclasses.replace(snap, packed=packed), "running past its end")


def test_kernel_parameters_that_are_not_the_scenarios_are_refused():
    world = crowded()
    snap = world.snapshot()
    for params in (np.full_like(snap.params, np.nan), snap.params * 2, snap.params[:-1]):
        refused(world, dataclasses.replace(snap, params=params), "kernel parameters")


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("seeds", (-1, 1, 2, 3), "seed -1"),
        ("seeds", ("x", 1, 2, 3), "seed 'x'"),
        ("seeds", (None, 1, 2, 3), "seed None"),
        ("seeds", (0, 1), "2 seeds for 4"),
        ("t", -5, "step counter -5"),
        ("t", "7", "step counter '7'"),
        ("observed", 3, "observed flag"),
        ("engines", (), "0 engine states"),
        ("obstacles", ("rock",), "obstacles are not"),
    ],
)
def test_an_edited_field_is_refused(field, value, match):
    world = crowded()
    snap = world.snapshot()
    refused(world, dataclasses.replace(snap, **{field: value}), match)


def test_truncated_packed_rows_are_refused():
    world = crowded()
    snap = world.snapshot()
    for packed in (
        snap.packed[:, :-8].copy(),
        snap.packed[:2].copy(),
        snap.packed.astype(np.int16),
    ):
        refused(world, dataclasses.replace(snap, packed=packed), "packed rows")


def test_swapped_engine_states_are_refused():
    world = crowded()
    snap = world.snapshot()
    engines = list(snap.engines)
    engines[0], engines[1] = engines[1], engines[0]
    refused(world, dataclasses.replace(snap, engines=tuple(engines)), "another episode's")


def test_a_body_inside_an_obstacle_or_outside_the_paddock_is_refused():
    world = crowded(steps=60, scenario=load_scenario("rocks").replace(actuation_noise=0.5))
    rock = next(o for o in world.obstacles if isinstance(o, CircleObstacle))
    for where in (rock.center, (-3.0, 10.0), (world.scenario.paddock_size + 1.0, 50.0)):
        snap = world.snapshot()
        packed = snap.packed.copy()
        edited = dataclasses.replace(snap, packed=packed)
        edited.arrays["pos"][1, 0] = where
        # The engine's copy moved with it, so only the placement can be at fault.
        engines = list(snap.engines)
        data = engines[1].data.copy()
        data[section_start(data, 1) : section_start(data, 1) + 2] = np.array(where).view(np.int64)
        engines[1] = EngineState(data, engines[1].settings)
        refused(world, dataclasses.replace(edited, engines=tuple(engines)), "outside the paddock")


def test_a_refused_restore_into_one_slot_changes_nothing_anywhere():
    world = crowded()
    earlier = crowded(steps=40)
    snap = earlier.snapshot()
    data = snap.engines[2].data.copy()
    data[section_start(data, 2) + layout.NODE_PARENT] = 10**9
    refused(world, with_engine(snap, 2, data), "damaged")  # whole: t would go back to 40
    assert world.t == 120
    one = earlier.snapshot([2])
    refused(world, with_engine(one, 0, data), "damaged", into=[3])


@pytest.mark.parametrize(
    ("setting", "value"),
    [("iterations", 13), ("collision_slop", 0.02), ("damping", 0.9), ("gravity", (0.0, -0.5))],
)
def test_a_space_with_settings_changed_by_hand_continues_exactly(setting, value):
    world = crowded(steps=40, seeds=(5, 6))
    for space in world.spaces:
        setattr(space, setting, value)
    for _ in range(20):
        world.step(STROMBOM(world.observe()))
    snap = world.snapshot()
    copy = World(world.scenario, [5, 6])  # its spaces keep the world's own settings
    copy.restore(snap)
    assert all(getattr(s, setting) == getattr(world.spaces[0], setting) for s in copy.spaces)
    for _ in range(60):
        world.step(STROMBOM(world.observe()))
        copy.step(STROMBOM(copy.observe()))
    assert np.array_equal(world.pos, copy.pos)


def test_damaged_solver_settings_are_refused():
    world = crowded()
    snap = world.snapshot()
    for settings in (np.full(8, np.nan), np.zeros(3), np.array([0.5, 0, 0, 1, 0, 0.1, 0.1, 3.0])):
        engines = tuple(EngineState(e.data, settings) for e in snap.engines)
        refused(world, dataclasses.replace(snap, engines=engines), "solver setting")
