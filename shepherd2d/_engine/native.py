"""Raw memory and C calls from compiled kernels: the few intrinsics that let a numba kernel
read and write the engine's structs and call its C functions by address.

The snapshot kernels (:mod:`.capture`, :mod:`.restore`) read and write Chipmunk's structs
through the loads and stores; the compiled physics step (:mod:`.bulk_io`) steps every
running episode's space in one kernel through :func:`call_step` and :func:`call_each_body`,
the same C functions at the same arguments as its Python loop, without the Python call
around each.  Only compiled code can run them: under ``NUMBA_DISABLE_JIT=1`` nothing here
is called (the physics takes its Python loop and snapshots are refused in one line).
Addresses are passed as ``int64`` arguments, never baked into the machine code, so the
kernels stay cacheable across processes (and address-space layouts).
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

_PTR = ir.IntType(8).as_pointer()


def _load(nbtype: types.Type, irtype: ir.Type):  # type: ignore[no-untyped-def]
    @intrinsic
    def load(typingctx, address):  # type: ignore[no-untyped-def]
        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            return builder.load(builder.inttoptr(args[0], ir.PointerType(irtype)))

        return nbtype(types.int64), codegen

    return load


def _store(nbtype: types.Type, irtype: ir.Type):  # type: ignore[no-untyped-def]
    @intrinsic
    def store(typingctx, address, value):  # type: ignore[no-untyped-def]
        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            builder.store(args[1], builder.inttoptr(args[0], ir.PointerType(irtype)))
            return context.get_dummy_value()

        return types.void(types.int64, nbtype), codegen

    return store


ld64 = _load(types.int64, ir.IntType(64))
ld32 = _load(types.uint32, ir.IntType(32))
ld8 = _load(types.uint8, ir.IntType(8))
ldf64 = _load(types.float64, ir.DoubleType())
st64 = _store(types.int64, ir.IntType(64))
st32 = _store(types.uint32, ir.IntType(32))
st8 = _store(types.uint8, ir.IntType(8))
stf64 = _store(types.float64, ir.DoubleType())


@intrinsic
def call_step(typingctx, function, space, dt):  # type: ignore[no-untyped-def]
    """``function(space, dt)`` for a C function ``void (*)(cpSpace *, double)`` at the
    address ``function`` (``cpSpaceStep``)."""

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        fnty = ir.FunctionType(ir.VoidType(), [_PTR, ir.DoubleType()])
        target = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(target, [builder.inttoptr(args[1], _PTR), args[2]])
        return context.get_dummy_value()

    return types.void(types.int64, types.int64, types.float64), codegen


@intrinsic
def call_f64(typingctx, function, space):  # type: ignore[no-untyped-def]
    """``function(space)`` for a C function ``double (*)(cpSpace *)`` at the address
    ``function`` (``cpSpaceGetCurrentTimeStep``)."""

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        fnty = ir.FunctionType(ir.DoubleType(), [_PTR])
        target = builder.inttoptr(args[0], fnty.as_pointer())
        return builder.call(target, [builder.inttoptr(args[1], _PTR)])

    return types.float64(types.int64, types.int64), codegen


@intrinsic
def call_each_body(typingctx, function, space, iterator, data):  # type: ignore[no-untyped-def]
    """``function(space, iterator, data)`` for a C function ``void (*)(cpSpace *,
    iterator, void *)`` at the address ``function`` (``cpSpaceEachBody``, and
    ``cpSpaceEachCachedArbiter``, whose iterator takes an arbiter)."""

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        fnty = ir.FunctionType(ir.VoidType(), [_PTR, _PTR, _PTR])
        target = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(target, [builder.inttoptr(a, _PTR) for a in args[1:]])
        return context.get_dummy_value()

    return types.void(types.int64, types.int64, types.int64, types.int64), codegen


__all__ = [
    "call_each_body",
    "call_f64",
    "call_step",
    "ld8",
    "ld32",
    "ld64",
    "ldf64",
    "st8",
    "st32",
    "st64",
    "stf64",
]
