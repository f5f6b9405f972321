"""Whether exact snapshots work here (:func:`snapshot_support`), checked once per process
on live probe spaces: the release is verified, numba's JIT is on, every struct field the
kernels touch reads back what pymunk's own API says it is, and a captured state written
into another space continues bit for bit."""

from __future__ import annotations

from functools import lru_cache

import cffi
import numba
import numpy as np
import pymunk

from . import state, support
from .capture import tree_leaf_shapes
from .layout import FFI
from .memory import address
from .probe import drive as _drive
from .probe import probe_space as _probe_space
from .state import SnapshotUnsupportedError


def check_layout(ffi_layout: cffi.FFI = FFI) -> str:
    """'' if every field the kernels touch reads back what pymunk says it is, on a live
    probe space, through the declarations ``ffi_layout`` (:data:`.layout.FFI`; a test
    hands it a declaration with a field moved to see the check refuse it)."""
    from pymunk._chipmunk import ffi, lib

    FFI = ffi_layout  # the declarations under check

    fields = {n: f.offset for n, f in ffi.typeof("struct cpArbiter").fields}
    ours = {n: f.offset for n, f in FFI.typeof("struct Arbiter").fields}
    if fields != ours or ffi.sizeof("struct cpContact") != FFI.sizeof("Contact"):
        return "pymunk's arbiter or contact struct differs from the expected one"
    episode, obstacles = _probe_space(1)
    episode.space.iterations = 13
    episode.space.collision_slop = 0.0625
    _drive(episode, 4, 1)
    space = FFI.cast("Space *", address(episode.space._space))
    s = episode.space
    if (
        space.iterations != 13
        or space.collisionSlop != 0.0625
        or space.collisionPersistence != s.collision_persistence
        or space.stamp != lib.cpSpaceGetTimestamp(s._space)
        or space.curr_dt != lib.cpSpaceGetCurrentTimeStep(s._space)
        or space.shapeIDCounter != lib.cpSpaceGetShapeIDCounter(s._space)
        or space.locked != 0
        or space.dynamicBodies.num != len(episode.bodies)
        or [
            int(FFI.cast("uintptr_t", space.dynamicBodies.arr[i]))
            for i in range(space.dynamicBodies.num)
        ]
        != [address(b._body) for b in episode.bodies]
        or space.dynamicShapes.staticIndex != space.staticShapes
        or space.staticShapes.dynamicIndex != space.dynamicShapes
        or space.sleepTimeThreshold != s.sleep_time_threshold
        or space.collisionHandlers.entries != 0
    ):
        return "the space struct differs from the expected one"
    arbiters = {address(a) for a in s._get_arbiters()}
    if not arbiters or space.cachedArbiters.entries != len(arbiters):
        return "the arbiter cache differs from the expected one"
    if (
        not {int(FFI.cast("uintptr_t", space.arbiters.arr[i])) for i in range(space.arbiters.num)}
        <= arbiters
    ):
        return "the solved-arbiter list differs from the expected one"
    for body in episode.bodies:
        b = FFI.cast("Body *", address(body._body))
        if (
            b.m != body.mass
            or b.p.x != body.position.x
            or b.v.y != body.velocity.y
            or b.i_inv != 0.0
            or int(FFI.cast("uintptr_t", b.space)) != address(s._space)
        ):
            return "the body struct differs from the expected one"

    # v_bias: with p and v zeroed, one unit of integration moves a body by exactly v_bias.
    def bias_of(body: pymunk.Body) -> float:
        b = FFI.cast("Body *", address(body._body))
        return abs(b.v_bias.x) + abs(b.v_bias.y)

    body = max(episode.bodies, key=bias_of)
    if bias_of(body) == 0.0:
        return "the probe space left no bias velocity to check"
    b = FFI.cast("Body *", address(body._body))
    bias = (b.v_bias.x, b.v_bias.y)
    body.position, body.velocity = (0.0, 0.0), (0.0, 0.0)
    lib.cpBodyUpdatePosition(body._body, 1.0)
    if tuple(body.position) != bias or (b.v_bias.x, b.v_bias.y) != (0.0, 0.0):
        return "the bias velocity is not where it was expected"
    table = state.space_table(episode, obstacles)
    for t, count in ((0, len(episode.bodies)), (1, len(table.shapes) - len(episode.bodies))):
        tree = FFI.cast("BBTree *", state.raw_tree(address(s._space), t))
        if tree.leaves.entries != count or tree.leafArray.num != count:
            return "the tree struct differs from the expected one"
        leaves = tree_leaf_shapes(state.raw_tree(address(s._space), t), table.shapes)
        expected = np.arange(count) + (0 if t == 0 else len(episode.bodies))
        if not np.array_equal(leaves, expected):
            return "the tree's leaves are not the space's shapes"
    return ""


def check_round_trip() -> str:
    """'' if a captured state written into another space continues bit for bit."""
    source, obstacles = _probe_space(2)
    target, target_obstacles = _probe_space(2)
    _drive(source, 6, 3)
    _drive(target, 9, 4)  # another history: other trees, arbiters and stamps
    captured = state.capture(source, obstacles)
    why = state.mismatch(target, target_obstacles, captured)
    if why:
        return why
    state.restore(target, target_obstacles, captured)
    if not state.capture(target, target_obstacles).same_as(captured):
        return "a restored space does not read back as the captured state"
    a, b = _drive(source, 40, 5), _drive(target, 40, 5)
    if not np.array_equal(a, b):
        return "a restored space does not continue as its original"
    return ""


@lru_cache(maxsize=1)
def snapshot_support() -> tuple[bool, str]:
    """Whether exact snapshots work here, and why (not), in one line: the installed pymunk
    must be verified for them (:mod:`.support`), numba's JIT must be on (the kernels read
    and write the engine's memory through intrinsics only compiled code can run), and the
    struct layouts and a round trip must check out on a live space.  Never raises."""
    ok, why = support.allowed("snapshots", pymunk.version)
    if not ok:
        return False, why
    if numba.config.DISABLE_JIT:
        return False, "exact snapshots need numba's compiled kernels (NUMBA_DISABLE_JIT=1 is set)"
    try:
        why = check_layout() or check_round_trip()
    except SnapshotUnsupportedError as exc:
        why = str(exc)
    except Exception as exc:  # a probe that cannot even run: a refusal, never a crash here
        why = f"the self-check failed ({type(exc).__name__}: {exc})"
    if why:
        return False, f"pymunk {pymunk.version}: {why}"
    return True, f"pymunk {pymunk.version} verified"
