"""Bulk pymunk I/O for one space: read every position, write every velocity, step.

``pymunk.batch`` allocates a small C struct and looks up the iterator on every
call, and ``Space.step`` runs Python-side bookkeeping for callbacks we never use;
at ~2 us each these would cost more than the physics of a 21-body paddock.  The
fast path keeps the same C calls (``cpSpaceEachBody`` with pymunk's own batch
iterators, ``cpSpaceStep``) with the structs built once.  It relies on pymunk
internals, so it is checked at start-up and replaced by the public API
(``FAST = False``) if they are missing; ``tests/test_world.py`` checks that both
paths give bit-identical trajectories.
"""

from __future__ import annotations

import numpy as np
import pymunk
import pymunk.batch as pmb

try:  # pymunk internals used by the fast path
    from pymunk._chipmunk import ffi as _ffi
    from pymunk._chipmunk import lib as _lib

    _GET = _ffi.addressof(_lib, "pmSpaceBodyGetIteratorFuncBatched")
    _SET = _ffi.addressof(_lib, "pmSpaceBodySetIteratorFuncBatched")
    FAST_AVAILABLE = True
except (ImportError, AttributeError):  # pragma: no cover - depends on the pymunk build
    FAST_AVAILABLE = False

FAST = FAST_AVAILABLE
"""Use the fast path (module-level switch; tests flip it to compare both paths)."""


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
