"""Stage 4, physics: the pymunk spaces, bulk I/O, sub-steps and hard static geometry.

Each episode has its own ``pymunk.Space`` (built by :class:`EpisodeSpace`) with static
segment walls, static obstacle shapes and one dynamic circle body per sheep and dog.
A step's desired displacements are written as velocities (one step lasts one time
unit, so a displacement per step is a velocity: an impulse m * dv) and the engine
integrates them in sub-steps, resolving contacts between bodies.  Static geometry is
hard: after the step any body the soft contacts let sink into a wall or obstacle is
put back (:func:`enforce_bounds`).

Bulk I/O.

``pymunk.batch`` allocates a small C struct and looks up the iterator on every
call, and ``Space.step`` runs Python-side bookkeeping for callbacks we never use;
at ~2 us each these would cost more than the physics of a 21-body paddock.  The
fast path keeps the same C calls (``cpSpaceEachBody`` with pymunk's own batch
iterators, ``cpSpaceStep``) with the structs built once.  It relies on pymunk
internals, which a pymunk release may change without notice, so it is used only on
the pymunk versions in :data:`VERIFIED_PYMUNK` (each checked bit-for-bit against the
public path by ``tests/shepherd2d/test_physics_io.py``) and only if those internals are present
at start-up; anything else falls back to the public API (``FAST = False``, the reason
in :data:`FAST_REASON`), which gives the same results, only slower.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pymunk
import pymunk.batch as pmb

from .compiled import jit
from .geometry import admitted, cached_pieces, keep_out_from
from .kernel_params import P_DOG_R, P_SHEEP_R, P_SIZE
from .native import call_each_body, call_step, ld32, ld64, ldf64, st32
from .obstacles import CircleObstacle, Obstacle
from .terrain import Terrain

VERIFIED_PYMUNK: tuple[str, ...] = ("7.1.0", "7.2.0", "7.3.1", "7.4.0")
"""pymunk versions on which the fast path was run against the public API and gave
bit-identical trajectories and metrics (``tests/shepherd2d/test_physics_io.py`` with that version
first on ``PYTHONPATH``).  The fast path reads and writes pymunk's private cffi structs,
so a release that is not listed may have moved them; it gets the public path."""


_NUM, _ARR = 0, 8
"""Offsets of ``num`` and ``arr`` in pymunk's ``pmFloatArray`` (``int num, max; cpFloat
*arr``): constants, so that the cached kernels may fold them in; checked at start-up."""


def _check_internals() -> None:
    """Touch every pymunk internal the fast path uses; raises if one is missing."""
    if (_ffi.offsetof("pmFloatArray", "num"), _ffi.offsetof("pmFloatArray", "arr")) != (
        _NUM,
        _ARR,
    ):
        raise ValueError("pmFloatArray has another layout")
    buf = pmb.Buffer()
    data = _ffi.new("pmBatchedData *")
    data.fields = pmb.BodyFields.POSITION.value
    data.floatArray = buf._float_arr
    data.intArray = buf._int_arr
    _ = buf._float_arr.num, buf._float_arr.arr, pymunk.Space()._space
    _ = _lib.cpSpaceEachBody, _lib.cpSpaceStep


try:  # pymunk internals used by the fast path
    from pymunk._chipmunk import ffi as _ffi
    from pymunk._chipmunk import lib as _lib

    _GET = _ffi.addressof(_lib, "pmSpaceBodyGetIteratorFuncBatched")
    _SET = _ffi.addressof(_lib, "pmSpaceBodySetIteratorFuncBatched")
    _check_internals()
    FAST_AVAILABLE = True
except Exception:  # pragma: no cover - any failure (import, attribute, cffi type) means "absent"
    FAST_AVAILABLE = False


def _address(cdata: object) -> int:
    return int(_ffi.cast("intptr_t", cdata))


if FAST_AVAILABLE:
    C_FUNCTIONS = np.array(
        [
            _address(_ffi.addressof(_lib, "cpSpaceStep")),
            _address(_ffi.addressof(_lib, "cpSpaceEachBody")),
            _address(_GET),
            _address(_SET),
        ],
        dtype=np.int64,
    )
    """Addresses of ``cpSpaceStep``, ``cpSpaceEachBody`` and pymunk's batch get and set
    iterators, for :func:`advance_spaces` (looked up in this process: never cached)."""
else:  # pragma: no cover
    C_FUNCTIONS = np.zeros(4, dtype=np.int64)

IO_COLUMNS = 6
"""Per space, the addresses :func:`advance_spaces` works with: the space, the batched data
of its reads, writes and resets, and the float arrays of its reads and writes
(:meth:`SpaceIO.addresses`)."""


def fast_path_allowed(version: str, internals: bool) -> tuple[bool, str]:
    """Whether the fast path may run on pymunk ``version`` with the internals present
    (``internals``) or not, and why, in a few words for the benchmark's report.

    Pure, so that the rule can be tested for versions other than the installed one."""
    if not internals:
        return False, f"pymunk {version} lacks the internals of the fast path"
    if version not in VERIFIED_PYMUNK:
        verified = ", ".join(VERIFIED_PYMUNK)
        return False, f"pymunk {version} not verified for the fast path; verified: {verified}"
    return True, f"pymunk {version} verified"


def decide_path() -> tuple[bool, str]:
    """The start-up choice for the installed pymunk (tests call it again after
    patching ``pymunk.version``, to run the choice an unverified release would get)."""
    return fast_path_allowed(pymunk.version, FAST_AVAILABLE)


FAST, FAST_REASON = decide_path()
"""``FAST``: new spaces use the fast path (module-level switch; tests and the benchmark
flip it to compare both paths).  ``FAST_REASON``: why the start-up choice was made."""

COMPILED = not numba.config.DISABLE_JIT
"""Worlds whose spaces are all on the fast path step them in one compiled call
(:func:`advance_spaces`) rather than a Python loop over :meth:`SpaceIO.advance`: the same
C calls, bit for bit.  A module-level switch read when a world (or a restarted episode)
gets its spaces; tests and ``bench --io`` flip it to compare the two.  Off when numba's JIT
is (``NUMBA_DISABLE_JIT=1``): the C calls go through intrinsics, which only compiled code
can run."""


def io_path() -> str:
    """The bulk-I/O path new spaces get and why, as ``python -m shepherd2d bench`` prints it."""
    if FAST and FAST_AVAILABLE:
        return f"fast ({FAST_REASON})"
    if decide_path()[0]:  # allowed, but ``FAST`` was switched off by hand
        return "public API (FAST switched off)"
    return f"public API ({FAST_REASON})"


class SpaceIO:
    """Positions out of, velocities into, and steps of one pymunk space.

    ``velocities`` is a caller-owned (R, 2) float64 array with one row per body
    record in pymunk's native order (dynamic bodies in insertion order, then static).
    """

    def __init__(self, space: pymunk.Space, velocities: np.ndarray) -> None:
        self.space = space
        self._set_buffer = pmb.Buffer()
        self._set_buffer.set_float_buf(velocities.reshape(-1))
        self._get_buffer = pmb.Buffer()
        self._view: np.ndarray | None = None  # numpy view of the read buffer (fast path)
        self._view_ptr: object = None
        # Public path: positions at the start of the step, for the trial's reset.
        self._start = np.zeros_like(velocities)
        self._start_buffer = pmb.Buffer()
        self._start_buffer.set_float_buf(self._start.reshape(-1))
        self.fast = FAST and FAST_AVAILABLE and not space.threaded
        if self.fast:
            self._cspace = space._space
            self._get_data = _ffi.new("pmBatchedData *")
            self._get_data.fields = pmb.BodyFields.POSITION.value
            self._get_data.floatArray = self._get_buffer._float_arr
            self._get_data.intArray = self._get_buffer._int_arr
            self._set_data = _ffi.new("pmBatchedData *")
            self._set_data.fields = pmb.BodyFields.VELOCITY.value
            self._set_data.floatArray = self._set_buffer._float_arr
            self._set_data.intArray = self._set_buffer._int_arr
            # The trial's reset writes back what the last read left in the read buffer:
            # the positions at the start of the step.
            self._reset_data = _ffi.new("pmBatchedData *")
            self._reset_data.fields = pmb.BodyFields.POSITION.value
            self._reset_data.floatArray = self._get_buffer._float_arr
            self._reset_data.intArray = self._get_buffer._int_arr
            space.step(0.0)  # lets pymunk run its one-off checks of newly added bodies

    def addresses(self) -> np.ndarray:
        """This space's row of :data:`IO_COLUMNS` addresses for :func:`advance_spaces`
        (fast path only)."""
        if not self.fast:
            raise ValueError("SpaceIO.addresses: the space is on the public path")
        return np.array(
            [
                _address(self._cspace),
                _address(self._get_data),
                _address(self._set_data),
                _address(self._reset_data),
                _address(self._get_buffer._float_arr),
                _address(self._set_buffer._float_arr),
            ],
            dtype=np.int64,
        )

    def read_into(self, out: np.ndarray) -> None:
        """Copy the positions of the first ``len(out)`` body records into ``out``."""
        buf = self._get_buffer
        if not self.fast:
            buf.clear()
            pmb.get_space_bodies(self.space, pmb.BodyFields.POSITION, buf)
            positions = np.frombuffer(buf.float_buf()).reshape(-1, 2)
            self._start[:] = positions
            out[:] = positions[: len(out)]
            return
        arr = buf._float_arr
        arr.num = 0
        _lib.cpSpaceEachBody(self._cspace, _GET, self._get_data)
        if self._view is None or arr.arr != self._view_ptr:  # first read or reallocated
            self._view = np.frombuffer(buf.float_buf()).reshape(-1, 2)
            self._view_ptr = arr.arr
        out[:] = self._view[: len(out)]

    def _write(self, buffer: pmb.Buffer, data: object, fields: pmb.BodyFields) -> None:
        if self.fast:
            arr = buffer._float_arr
            num = arr.num
            arr.num = 0
            _lib.cpSpaceEachBody(self._cspace, _SET, data)
            arr.num = num
        else:
            pmb.set_space_bodies(self.space, fields, buffer)

    def advance(self, substeps: int, trial: bool = True) -> None:
        """Write the caller's velocities (an impulse m * dv per body) and advance one
        time unit in ``substeps`` sub-steps, contacts solved on the new velocities first.

        Chipmunk integrates positions before it detects and solves contacts, so a
        velocity written from outside would move bodies unconstrained for a sub-step.
        A trial sub-step moves the bodies to where they are heading, detects the
        contacts there and solves them (removing motion into other bodies and adding
        the push-out of any overlap); the bodies are then put back where they started
        and the real sub-steps integrate the solved velocities.  The trial step has the
        same length as the real ones so that chipmunk's warm-starting stays consistent.
        ``trial=False`` skips it when the caller knows no two bodies will touch.
        """
        dt = 1.0 / substeps
        if self.fast:
            cspace, step = self._cspace, _lib.cpSpaceStep
            self._write(self._set_buffer, self._set_data, pmb.BodyFields.VELOCITY)
            if trial:
                step(cspace, dt)
                self._write(self._get_buffer, self._reset_data, pmb.BodyFields.POSITION)
            for _ in range(substeps):
                step(cspace, dt)
        else:
            pmb.set_space_bodies(self.space, pmb.BodyFields.VELOCITY, self._set_buffer)
            if trial:
                self.space.step(dt)
                pmb.set_space_bodies(self.space, pmb.BodyFields.POSITION, self._start_buffer)
            for _ in range(substeps):
                self.space.step(dt)


@jit(inline="always")
def _write_bodies(functions: np.ndarray, space: int, data: int, array: int) -> None:
    """:meth:`SpaceIO._write` on the fast path: every body record from ``array``."""
    num = ld32(array + _NUM)
    st32(array + _NUM, np.uint32(0))
    call_each_body(functions[1], space, functions[3], data)
    st32(array + _NUM, num)


@jit()
def advance_spaces(
    table: np.ndarray,
    running: np.ndarray,
    substeps: np.ndarray,
    trial: np.ndarray,
    functions: np.ndarray,
    pos: np.ndarray,
    n_bodies: int,
) -> None:
    """:meth:`SpaceIO.advance` then :meth:`SpaceIO.read_into` of every episode in
    ``running``, in one compiled call: the same C functions with the same arguments in
    the same order as the Python loop over the spaces (``table``: a row of
    :meth:`SpaceIO.addresses` per episode; ``functions``: :data:`C_FUNCTIONS`), so the
    results are the same bit for bit, without a Python call around each."""
    step, each = functions[0], functions[1]
    for i in range(running.shape[0]):
        e = running[i]
        space, n = table[e, 0], substeps[e]
        dt = 1.0 / n
        _write_bodies(functions, space, table[e, 2], table[e, 5])
        if trial[e]:
            call_step(step, space, dt)
            _write_bodies(functions, space, table[e, 3], table[e, 4])
        for _ in range(n):
            call_step(step, space, dt)
    for i in range(running.shape[0]):
        e = running[i]
        array = table[e, 4]
        st32(array + _NUM, np.uint32(0))
        call_each_body(each, table[e, 0], functions[2], table[e, 1])
        values = ld64(array + _ARR)
        for b in range(n_bodies):
            pos[e, b, 0] = ldf64(values + 16 * b)
            pos[e, b, 1] = ldf64(values + 16 * b + 8)


WALL_THICKNESS = 10.0
"""Half-thickness of the static wall segments (m); far more than any sub-step's travel."""
CONTACT_MARGIN = 0.05
"""Bodies closer than their radii plus this (m) count as touching for the contact trial."""


def _frictionless(shape: pymunk.Shape) -> pymunk.Shape:
    shape.friction = 0.0
    shape.elasticity = 0.0
    return shape


class EpisodeSpace:
    """One episode's pymunk space: walls, bodies (sheep, then dogs) and obstacle shapes."""

    def __init__(
        self,
        *,
        size: float,
        solver_iterations: int,
        bodies: list[tuple[np.ndarray, float, float]],
    ) -> None:
        """``bodies``: (position, radius, mass) of every sheep, then every dog."""
        self.space = space = pymunk.Space()
        space.iterations = solver_iterations
        w = WALL_THICKNESS
        lo, hi = -2 * w, size + 2 * w  # segments overlap at the corners: no gap to slip out
        walls = (
            ((lo, -w), (hi, -w)),
            ((size + w, lo), (size + w, hi)),
            ((hi, size + w), (lo, size + w)),
            ((-w, hi), (-w, lo)),
        )
        self.walls: list[pymunk.Shape] = []
        for a, b in walls:
            self.walls.append(_frictionless(pymunk.Segment(space.static_body, a, b, w)))
            space.add(self.walls[-1])
        self.bodies: list[pymunk.Body] = []
        self.circles: list[pymunk.Shape] = []
        for position, radius, mass in bodies:
            body = pymunk.Body(mass, math.inf)
            body.position = (float(position[0]), float(position[1]))
            self.circles.append(_frictionless(pymunk.Circle(body, radius)))
            space.add(body, self.circles[-1])
            self.bodies.append(body)
        self.obstacle_shapes: dict[int, list[pymunk.Shape]] = {}
        self.revision = 0
        """Counts changes to the obstacle shapes (a snapshot's table of shapes keys on it)."""
        self.io: SpaceIO | None = None

    def record_count(self) -> int:
        """Body records pymunk's batch API reports for this space (dynamic + static)."""
        buf = pmb.Buffer()
        pmb.get_space_bodies(self.space, pmb.BodyFields.POSITION, buf)
        return len(np.frombuffer(buf.float_buf())) // 2

    def attach_io(self, velocities: np.ndarray) -> SpaceIO:
        """Bulk I/O writing velocities from the caller's (R, 2) array."""
        self.io = SpaceIO(self.space, velocities)
        return self.io

    def add_obstacle(self, obstacle: Obstacle) -> None:
        shapes: list[pymunk.Shape] = []
        body = self.space.static_body
        if isinstance(obstacle, CircleObstacle):
            shapes.append(pymunk.Circle(body, obstacle.radius, obstacle.center))
        else:
            shapes.extend(pymunk.Poly(body, piece) for piece in cached_pieces(obstacle))
        self.space.add(*(_frictionless(s) for s in shapes))
        self.obstacle_shapes[id(obstacle)] = shapes
        self.revision += 1

    def remove_obstacle(self, obstacle: Obstacle) -> None:
        self.space.remove(*self.obstacle_shapes.pop(id(obstacle)))
        self.revision += 1

    def place(self, index: int, position: np.ndarray, *, stop: bool = False) -> None:
        """Move body ``index`` to ``position`` (and zero its velocity when ``stop``)."""
        body = self.bodies[index]
        body.position = (float(position[0]), float(position[1]))
        if stop:
            body.velocity = (0.0, 0.0)


@jit(inline="always")
def _touches(
    xs: np.ndarray, ys: np.ndarray, a: int, b: int, n_sheep: int, sheep_r: float, dog_r: float
) -> bool:
    reach = (sheep_r if a < n_sheep else dog_r) + (sheep_r if b < n_sheep else dog_r)
    reach += CONTACT_MARGIN
    dx, dy = xs[b] - xs[a], ys[b] - ys[a]
    return dx * dx + dy * dy < reach * reach


@jit()
def plan_substeps(
    pos: np.ndarray,
    disp: np.ndarray,
    n_sheep: int,
    n_dogs: int,
    prm: np.ndarray,
    active: np.ndarray,
    max_travel: float,
    substeps: np.ndarray,
    trial: np.ndarray,
) -> None:
    """Per episode: how many sub-steps keep every body's travel below ``max_travel``,
    and whether two bodies would touch after the first sub-step (only then is the
    contact trial step needed; static geometry is already kept out by the kernels)."""
    sheep_r, dog_r = prm[P_SHEEP_R], prm[P_DOG_R]
    n_b = n_sheep + n_dogs
    xs = np.empty(n_b)
    ys = np.empty(n_b)
    for k in range(disp.shape[0]):
        if not active[k]:
            substeps[k] = 0
            trial[k] = False
            continue
        best = 0.0
        for b in range(n_b):
            d2 = disp[k, b, 0] * disp[k, b, 0] + disp[k, b, 1] * disp[k, b, 1]
            if d2 > best:
                best = d2
        n = max(1, math.ceil(math.sqrt(best) / max_travel - 1e-12))
        substeps[k] = n
        for b in range(n_b):
            xs[b] = pos[k, b, 0] + disp[k, b, 0] / n
            ys[b] = pos[k, b, 1] + disp[k, b, 1] / n
        touching = False
        if n_b <= 64:  # small flocks: every pair is cheaper than a sort
            for a in range(n_b):
                for b in range(a + 1, n_b):
                    if _touches(xs, ys, a, b, n_sheep, sheep_r, dog_r):
                        touching = True
                        break
                if touching:
                    break
            trial[k] = touching
            continue
        # Sort and sweep along x: only bodies closer in x than the largest reach can touch.
        order = np.argsort(xs)
        max_reach = 2.0 * max(sheep_r, dog_r) + CONTACT_MARGIN
        for ia in range(n_b):
            a = order[ia]
            for ib in range(ia + 1, n_b):
                b = order[ib]
                if xs[b] - xs[a] >= max_reach:
                    break
                if _touches(xs, ys, a, b, n_sheep, sheep_r, dog_r):
                    touching = True
                    break
            if touching:
                break
        trial[k] = touching


@jit()
def enforce_bounds(
    pos: np.ndarray,
    start: np.ndarray,
    n_sheep: int,
    n_dogs: int,
    prm: np.ndarray,
    active: np.ndarray,
    terrain: Terrain,
    moved: np.ndarray,
) -> int:
    """Put back any body the engine's soft contacts let sink into a wall or obstacle.

    Chipmunk resolves overlaps gradually (and a crowd can shove a body into a wall),
    so after each step bodies are projected onto the admissible region
    (:func:`.geometry.keep_out_from`, never further than from where the body started the
    step, ``start``); ``moved[k, b]`` marks the ones whose positions must be written
    back.  Returns how many moved.
    """
    geo = terrain.geometry
    size, sheep_r, dog_r = prm[P_SIZE], prm[P_SHEEP_R], prm[P_DOG_R]
    s_clear, s_cell = geo.clear, geo.clear_cell
    open_field = geo.circles.shape[0] == 0 and geo.outline_start.shape[0] <= 1
    count = 0
    for k in range(pos.shape[0]):
        if not active[k]:
            continue
        for b in range(n_sheep + n_dogs):
            radius = sheep_r if b < n_sheep else dog_r
            x, y = pos[k, b, 0], pos[k, b, 1]
            if open_field:
                if radius <= x <= size - radius and radius <= y <= size - radius:
                    continue
            elif admitted(s_clear, s_cell, x, y, radius, size):
                continue
            qx, qy = keep_out_from(x, y, start[k, b, 0], start[k, b, 1], radius, size, geo)
            if qx != x or qy != y:
                pos[k, b, 0], pos[k, b, 1] = qx, qy
                moved[k, b] = True
                count += 1
    return count
