"""Engine memory a restore needs beyond what the target space holds, from Chipmunk's own
allocator.

A restore rewires the target space's objects; where the state holds more pairs, bins,
arbiters or contacts than the space has spare, new ones are handed over in blocks that the
engine frees itself with the object owning them (each block is pushed onto that object's
``allocatedBuffers`` array, as Chipmunk's own pools do).  The blocks therefore come from
Chipmunk's allocator, through functions pymunk's cffi module exports
(``cpContactArrAlloc``: a zeroed ``calloc``; ``cpArrayPush``: its array growth), never from
this process's C library: on a platform where the extension links another C runtime than
the interpreter (Windows), a block from ``ctypes``' ``calloc`` freed by Chipmunk would
corrupt the heap.  Words are read and written through pymunk's ``ffi``, which works on
every platform pymunk does.
"""

from __future__ import annotations

import numpy as np

from .layout import AR_ARR, AR_MAX, AR_NUM


def _lib() -> object:
    from pymunk._chipmunk import lib

    return lib


def _ffi() -> object:
    from pymunk._chipmunk import ffi

    return ffi


def address(cdata: object) -> int:
    """The address a cffi pointer holds."""
    return int(_ffi().cast("uintptr_t", cdata))  # type: ignore[attr-defined]


def word(address: int) -> int:
    """The 64-bit word at ``address``."""
    return int(_ffi().cast("int64_t *", address)[0])  # type: ignore[attr-defined]


def _int32(address: int) -> int:
    return int(_ffi().cast("int32_t *", address)[0])  # type: ignore[attr-defined]


def _set_int32(address: int, value: int) -> None:
    _ffi().cast("int32_t *", address)[0] = value  # type: ignore[attr-defined]


def grow_array(array: int, more: int) -> None:
    """Give the Chipmunk ``cpArray`` at ``array`` room for ``more`` entries beyond its
    capacity, growing it with ``cpArrayPush`` (Chipmunk's own reallocation) and leaving its
    entries and count as they were."""
    ffi, lib = _ffi(), _lib()
    num = _int32(array + AR_NUM)
    target = _int32(array + AR_MAX) + more
    cp_array = ffi.cast("cpArray *", array)  # type: ignore[attr-defined]
    while _int32(array + AR_MAX) < target:
        _set_int32(array + AR_NUM, _int32(array + AR_MAX))  # full: the push grows it
        lib.cpArrayPush(cp_array, ffi.NULL)  # type: ignore[attr-defined]
    _set_int32(array + AR_NUM, num)
    if word(array + AR_ARR) == 0:
        raise MemoryError("restore: could not grow an engine array")


def engine_block(owner_buffers: int, count: int, size: int) -> np.ndarray:
    """``count`` zeroed slots of ``size`` bytes in one block of Chipmunk's memory, which the
    engine frees with the object owning ``owner_buffers`` (the ``cpArray`` of buffers a
    tree, a hash set or the space allocates its pairs, bins or arbiters in).  Returns the
    slots' addresses."""
    ffi, lib = _ffi(), _lib()
    contact = int(ffi.sizeof("struct cpContact"))  # type: ignore[attr-defined]
    units = max(1, -(-max(1, count) * size // contact))
    block = lib.cpContactArrAlloc(units)  # type: ignore[attr-defined]
    if block == ffi.NULL:  # type: ignore[attr-defined]
        raise MemoryError("restore: could not allocate engine memory")
    lib.cpArrayPush(ffi.cast("cpArray *", owner_buffers), block)  # type: ignore[attr-defined]
    start = int(ffi.cast("intptr_t", block))  # type: ignore[attr-defined]
    return start + size * np.arange(count, dtype=np.int64)
