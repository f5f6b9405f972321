"""What a snapshot design without the engine's raw structs would cost: the broad phase rebuilt
before every step, so that the state between steps is only the bodies' positions.

    python tools/tree_rebuild_cost.py [--episodes 20] [--steps 300] [--repeats 5]

Exact snapshots need everything of a pymunk space that decides its future; its
bounding-box tree and cached contacts are not in pymunk's public API, so the engine room
(``shepherd2d/_engine``) reads and writes Chipmunk's structs.  The alternative measured
here makes that state canonical instead: before each step every body's shape is removed
from its space and added again in a fixed order, with the shape-id counter reset (a fresh,
deterministic tree and no cached contact), and the bias velocities zeroed.  A snapshot
would then be the bodies' positions.  The C calls are made from a compiled loop, as the
physics step makes its own, so only Chipmunk's work is added.  This prints the cost per
episode-step of debie2021 (Strombom, actuation noise 0.5) with and without the rebuild,
alternating runs in one process, the best of each, and their ratio; nothing is changed in
the world's results but by the rebuild itself.  Exit status 0, or 2 on bad arguments.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _intrinsics():  # type: ignore[no-untyped-def]
    from llvmlite import ir
    from numba import njit, types
    from numba.extending import intrinsic

    ptr = ir.IntType(8).as_pointer()

    @intrinsic
    def call_pp(typingctx, function, a, b):  # type: ignore[no-untyped-def]
        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            fnty = ir.FunctionType(ir.VoidType(), [ptr, ptr])
            target = builder.inttoptr(args[0], fnty.as_pointer())
            builder.call(target, [builder.inttoptr(args[1], ptr), builder.inttoptr(args[2], ptr)])
            return context.get_dummy_value()

        return types.void(types.int64, types.int64, types.int64), codegen

    @intrinsic
    def call_pu(typingctx, function, a, b):  # type: ignore[no-untyped-def]
        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            fnty = ir.FunctionType(ir.VoidType(), [ptr, ir.IntType(64)])
            target = builder.inttoptr(args[0], fnty.as_pointer())
            builder.call(target, [builder.inttoptr(args[1], ptr), args[2]])
            return context.get_dummy_value()

        return types.void(types.int64, types.int64, types.int64), codegen

    @intrinsic
    def call_pd(typingctx, function, a, dt):  # type: ignore[no-untyped-def]
        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            fnty = ir.FunctionType(ir.VoidType(), [ptr, ir.DoubleType()])
            target = builder.inttoptr(args[0], fnty.as_pointer())
            builder.call(target, [builder.inttoptr(args[1], ptr), args[2]])
            return context.get_dummy_value()

        return types.void(types.int64, types.int64, types.float64), codegen

    @njit
    def rebuild(table, running, fn, base):  # type: ignore[no-untyped-def]
        for i in range(running.shape[0]):
            e = running[i]
            space = table[e, 0]
            for b in range(1, table.shape[1] // 2):
                call_pp(fn[0], space, table[e, 2 * b])
            call_pu(fn[2], space, base)
            for b in range(1, table.shape[1] // 2):
                call_pp(fn[1], space, table[e, 2 * b])
            for b in range(1, table.shape[1] // 2):
                call_pd(fn[3], table[e, 2 * b + 1], 0.0)

    return rebuild


def _run(episodes: int, steps: int, rebuild_fn) -> float:  # type: ignore[no-untyped-def]
    from pymunk._chipmunk import ffi, lib

    from policies import StrombomPolicy
    from shepherd2d.scenario import debie2021
    from shepherd2d.world import World

    def address(x: object) -> int:
        return int(ffi.cast("intptr_t", x))

    world = World(debie2021().replace(actuation_noise=0.5), list(range(episodes)))
    policy = StrombomPolicy()
    if rebuild_fn is not None:
        names = ("cpSpaceRemoveShape", "cpSpaceAddShape", "cpSpaceSetShapeIDCounter",
                 "cpBodyUpdatePosition")  # fmt: skip
        fn = np.array([address(ffi.addressof(lib, n)) for n in names], dtype=np.int64)
        b_count = world.n_sheep + world.n_dogs
        table = np.zeros((episodes, 2 * (b_count + 1)), dtype=np.int64)
        for e, space in enumerate(world.spaces):
            table[e, 0] = address(space._space)
            bodies = [s.body for s in space.shapes if s.body is not space.static_body]
            shapes = [s for s in space.shapes if s.body is not space.static_body]
            for b, (shape, body) in enumerate(zip(shapes, bodies, strict=True)):
                table[e, 2 * (b + 1)] = address(shape._shape)
                table[e, 2 * (b + 1) + 1] = address(body._body)
        step = world._physics_step

        def rebuilt(prev, stage_times=None):  # type: ignore[no-untyped-def]
            rebuild_fn(table, np.flatnonzero(world.active), fn, 1000)
            return step(prev, stage_times)

        world._physics_step = rebuilt
    for _ in range(10):
        world.step(policy(world.observe()))
    start = time.perf_counter()
    for _ in range(steps):
        world.step(policy(world.observe()))
    return 1e6 * (time.perf_counter() - start) / (steps * episodes)


def _bounded(high: int):  # type: ignore[no-untyped-def]
    """An argparse type: a whole number in [1, ``high``], refused in one short line (a
    ``choices`` range would list every allowed number in its error)."""
    from shepherd2d.cli.common import number_text_reader
    from shepherd2d.params import Range

    return number_text_reader(Range(1, high), whole=True)


def main(argv: list[str] | None = None) -> int:
    """The measurement's line; exit 2 on bad arguments (one line), 0 when a reader of its
    output leaves early."""
    from evolve.cli.common import run_tool

    return run_tool("tree_rebuild_cost", lambda: _main(argv))


def _main(argv: list[str] | None) -> int:
    from shepherd2d.cli.common import OneLineParser

    parser = OneLineParser(prog="tree_rebuild_cost", description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=_bounded(1000), default=20, metavar="K")
    parser.add_argument("--steps", type=_bounded(100_000), default=300, metavar="T")
    parser.add_argument("--repeats", type=_bounded(100), default=5, metavar="R")
    args = parser.parse_args(argv)
    rebuild = _intrinsics()
    _run(2, 5, rebuild)  # compile
    plain, rebuilt = [], []
    for _ in range(args.repeats):
        plain.append(_run(args.episodes, args.steps, None))
        rebuilt.append(_run(args.episodes, args.steps, rebuild))
    today, then = min(plain), min(rebuilt)
    print(
        f"per episode-step, best of {args.repeats}: today {today:.2f} us, rebuilt before "
        f"every step {then:.2f} us: {then / today:.2f}x"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
