"""Bulk body I/O and the compiled physics step through pymunk's private cffi objects.

``pymunk.batch`` allocates a small C struct and looks up the iterator on every call, and
``Space.step`` runs Python-side bookkeeping for callbacks the world never uses; at ~2 us
each these would cost more than the physics of a 21-body paddock.  The fast path keeps the
same C calls (``cpSpaceEachBody`` with pymunk's own batch iterators, ``cpSpaceStep``) with
the structs built once, and :func:`advance_spaces` makes them for every running episode of
a world in one compiled call.  It relies on pymunk internals, which a release may change
without notice, so it runs only on the releases :data:`.support.PYMUNK_SUPPORT` lists for
``fast_io`` and only if those internals are present at start-up (:data:`FAST_AVAILABLE`);
:class:`SpaceIO` otherwise takes the public API, which gives the same results, only slower.
"""

from __future__ import annotations

import numpy as np
import pymunk
import pymunk.batch as pmb
from numba import types

from ..compiled import cfunc, jit
from . import support
from .native import call_each_body, call_f64, call_step, ld32, ld64, ldf64, st32, stf64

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


# ---------------------------------------------------------------------- warm starts
# Chipmunk carries each contact's accumulated impulse (jnAcc, jtAcc) into the next sub-step
# and applies it scaled by dt / prev_dt, but keeps the accumulator itself unscaled.  When a
# step takes fewer sub-steps than the one before (dt grows), the solver then starts from an
# impulse it believes is J while it applied J * dt / prev_dt, and can take back only J:
# the rest stays in the bodies as a kick (up to tens of metres in a crowd pressed into a
# pocket).  So before a step whose sub-step length differs from the last one's, every
# cached contact's accumulated impulses are scaled by dt / prev_dt and the space's last
# sub-step length is set to dt: Chipmunk then applies exactly what its accumulators hold
# (its own coefficient is 1), the impulse a contact force sustained over the new length.

CARRY_WORDS = 6
"""The block the rescale reads: [dt / prev_dt (a double's bits), then the offsets of an
arbiter's ``count`` and ``contacts``, the size of a contact, the offsets of its ``jnAcc``
and ``jtAcc``], offsets from pymunk's own cffi declarations of this release (handed over
at run time, so a cached kernel never holds another release's)."""


@cfunc(types.void(types.int64, types.int64))
def _rescale_arbiter(arbiter: int, block: int) -> None:
    """Chipmunk's arbiter iterator: scale one cached arbiter's accumulated impulses by the
    block's coefficient (:data:`CARRY_WORDS`)."""
    coef = ldf64(block)
    count = np.int64(ld32(arbiter + ld64(block + 8)))
    contacts = ld64(arbiter + ld64(block + 16))
    size, jn, jt = ld64(block + 24), ld64(block + 32), ld64(block + 40)
    for i in range(count):
        contact = contacts + i * size
        stf64(contact + jn, ldf64(contact + jn) * coef)
        stf64(contact + jt, ldf64(contact + jt) * coef)


def _carry_block() -> np.ndarray:
    block = np.zeros(CARRY_WORDS, dtype=np.int64)
    block[1:] = (
        _ffi.offsetof("struct cpArbiter", "count"),
        _ffi.offsetof("struct cpArbiter", "contacts"),
        _ffi.sizeof("struct cpContact"),
        _ffi.offsetof("struct cpContact", "jnAcc"),
        _ffi.offsetof("struct cpContact", "jtAcc"),
    )
    return block


try:  # the C API the rescale needs (exported by every pymunk 7 release verified here)
    _CARRY_BLOCK = _carry_block()
    _CARRY_ADDRESS = int(_CARRY_BLOCK.ctypes.data)
    _RESCALE = _ffi.cast("void (*)(struct cpArbiter *, void *)", _rescale_arbiter.address)
    _ = _lib.cpSpaceGetCurrentTimeStep, _lib.cpSpaceSetCurrentTimeStep
    _ = _lib.cpSpaceEachCachedArbiter
    CARRY_AVAILABLE = True
except Exception:  # pragma: no cover - a pymunk without them: warm starts as Chipmunk does
    CARRY_AVAILABLE = False
"""Whether warm starts are rescaled across a change of sub-step length."""


def carry_over(cspace: object, dt: float) -> None:
    """Before a step of sub-steps ``dt`` of the space ``cspace`` (a ``cpSpace *``): where
    the last sub-step had another length, scale the cached contact impulses to this one
    (see above).  The Python paths' twin of what :func:`advance_spaces` does."""
    if not CARRY_AVAILABLE:
        return
    prev = _lib.cpSpaceGetCurrentTimeStep(cspace)
    if prev != 0.0 and prev != dt:
        _CARRY_BLOCK.view(np.float64)[0] = dt / prev
        _lib.cpSpaceEachCachedArbiter(cspace, _RESCALE, _ffi.cast("void *", _CARRY_ADDRESS))
        _lib.cpSpaceSetCurrentTimeStep(cspace, dt)


F_STEP, F_EACH_BODY, F_GET, F_SET, F_GET_DT, F_SET_DT, F_EACH_ARBITER, F_RESCALE = range(8)
if FAST_AVAILABLE and CARRY_AVAILABLE:
    C_FUNCTIONS = np.array(
        [
            _address(_ffi.addressof(_lib, "cpSpaceStep")),
            _address(_ffi.addressof(_lib, "cpSpaceEachBody")),
            _address(_GET),
            _address(_SET),
            _address(_ffi.addressof(_lib, "cpSpaceGetCurrentTimeStep")),
            _address(_ffi.addressof(_lib, "cpSpaceSetCurrentTimeStep")),
            _address(_ffi.addressof(_lib, "cpSpaceEachCachedArbiter")),
            int(_rescale_arbiter.address),
            _CARRY_ADDRESS,
        ],
        dtype=np.int64,
    )
    """Addresses of ``cpSpaceStep``, ``cpSpaceEachBody``, pymunk's batch get and set
    iterators, the last sub-step length's getter and setter, the cached-arbiter iterator,
    the rescale callback and its block, for :func:`advance_spaces` (looked up in this
    process: never cached)."""
else:  # pragma: no cover
    C_FUNCTIONS = np.zeros(9, dtype=np.int64)
F_CARRY_BLOCK = 8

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
    return support.allowed("fast_io", version)


class SpaceIO:
    """Positions out of, velocities into, and steps of one pymunk space.

    ``velocities`` is a caller-owned (R, 2) float64 array with one row per body
    record in pymunk's native order (dynamic bodies in insertion order, then static).
    ``fast``: take the fast path where it is available (:data:`FAST_AVAILABLE`) and the
    space is not threaded; else the public API.
    """

    def __init__(self, space: pymunk.Space, velocities: np.ndarray, *, fast: bool) -> None:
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
        self.fast = fast and FAST_AVAILABLE and not space.threaded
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
        carry_over(self.space._space, dt)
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
    call_each_body(functions[F_EACH_BODY], space, functions[F_SET], data)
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
    step, each = functions[F_STEP], functions[F_EACH_BODY]
    block = functions[F_CARRY_BLOCK]
    for i in range(running.shape[0]):
        e = running[i]
        space, n = table[e, 0], substeps[e]
        dt = 1.0 / n
        prev = call_f64(functions[F_GET_DT], space)  # carry_over, compiled
        if prev != 0.0 and prev != dt:
            stf64(block, dt / prev)
            call_each_body(functions[F_EACH_ARBITER], space, functions[F_RESCALE], block)
            call_step(functions[F_SET_DT], space, dt)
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
        call_each_body(each, table[e, 0], functions[F_GET], table[e, 1])
        values = ld64(array + _ARR)
        for b in range(n_bodies):
            pos[e, b, 0] = ldf64(values + 16 * b)
            pos[e, b, 1] = ldf64(values + 16 * b + 8)
