"""Chipmunk, the C library inside pymunk, called from the compiled plant (``cdra_gym.physics.kernels``).

pymunk builds the bodies and pivots and steps them; the compiled inner loop calls the same Chipmunk
functions that pymunk's own ``Space.step`` and ``Body`` properties call (``cpSpaceStep``,
``cpBodySetAngle``, ...), by their addresses, so that a control step of every arm of a batch is one
call from Python. Python's pymunk wrappers around those functions only check arguments and run
callbacks, which the plant does not use.

This relies on two things pymunk does not promise, so ``self_test`` checks both at import and
fails with a clear message if a pymunk release changes them:

* the cffi objects behind a ``pymunk.Space`` and a ``pymunk.Body`` (``space._space``,
  ``body._body``) and the Chipmunk functions of ``pymunk._chipmunk_cffi.lib``;
* the C calling convention of ``cpVect`` (a struct of two doubles): passed like two doubles and
  returned like LLVM's ``{double, double}``, as on x86-64 and AArch64.

Under ``NUMBA_DISABLE_JIT=1`` (numba's switch for debugging the kernels as plain Python) the same
calls go through cffi instead.
"""

from __future__ import annotations

import numba
import numpy as np
import pymunk
from llvmlite import ir
from numba import types
from numba.extending import intrinsic
from pymunk._chipmunk_cffi import ffi, lib

from cdra_gym.physics import _jitcache

PYMUNK_VERSIONS = ("7.",)
"""pymunk releases whose internals this module was checked against (``self_test`` runs on any)."""

FUNCTIONS = (
    "cpSpaceStep",
    "cpBodySetTorque",
    "cpBodyGetAngle",
    "cpBodyGetAngularVelocity",
    "cpBodyGetVelocity",
    "cpBodyGetPosition",
    "cpBodySetAngle",
    "cpBodySetPosition",
    "cpBodySetVelocity",
    "cpBodySetAngularVelocity",
)
"""The Chipmunk functions the kernels call, in the order of ``function_table()``."""
(
    SPACE_STEP,
    SET_TORQUE,
    GET_ANGLE,
    GET_SPIN,
    GET_VELOCITY,
    GET_POSITION,
    SET_ANGLE,
    SET_POSITION,
    SET_VELOCITY,
    SET_SPIN,
) = range(len(FUNCTIONS))


def address(obj: pymunk.Space | pymunk.Body) -> int:
    """The address of the Chipmunk struct behind a pymunk Space or Body."""
    ptr = obj._space if isinstance(obj, pymunk.Space) else obj._body
    return int(ffi.cast("uintptr_t", ptr))


def function_table() -> np.ndarray:
    """The addresses of ``FUNCTIONS``, as the kernels take them (int64)."""
    return np.array([int(ffi.cast("uintptr_t", ffi.addressof(lib, name))) for name in FUNCTIONS], dtype=np.int64)


# ---------------------------------------------------------------------- compiled calls
_DOUBLE = ir.DoubleType()
_PTR = ir.IntType(8).as_pointer()
_VECT = ir.LiteralStructType([_DOUBLE, _DOUBLE])


def _callee(builder: ir.IRBuilder, fn: ir.Value, ret: ir.Type, args: list[ir.Type]) -> ir.Value:
    return builder.inttoptr(fn, ir.FunctionType(ret, args).as_pointer())


@intrinsic
def _call_f(typingctx, fn, obj, x):
    """void f(void *obj, double x)"""

    def codegen(context, builder, sig, args):
        f = _callee(builder, args[0], ir.VoidType(), [_PTR, _DOUBLE])
        builder.call(f, [builder.inttoptr(args[1], _PTR), args[2]])
        return context.get_dummy_value()

    return types.void(types.int64, types.int64, types.float64), codegen


@intrinsic
def _call_ff(typingctx, fn, obj, x, y):
    """void f(void *obj, cpVect v), the vector passed as two doubles"""

    def codegen(context, builder, sig, args):
        f = _callee(builder, args[0], ir.VoidType(), [_PTR, _DOUBLE, _DOUBLE])
        builder.call(f, [builder.inttoptr(args[1], _PTR), args[2], args[3]])
        return context.get_dummy_value()

    return types.void(types.int64, types.int64, types.float64, types.float64), codegen


@intrinsic
def _get_f(typingctx, fn, obj):
    """double f(void *obj)"""

    def codegen(context, builder, sig, args):
        f = _callee(builder, args[0], _DOUBLE, [_PTR])
        return builder.call(f, [builder.inttoptr(args[1], _PTR)])

    return types.float64(types.int64, types.int64), codegen


@intrinsic
def _get_ff(typingctx, fn, obj):
    """cpVect f(void *obj), returned as {double, double}"""

    def codegen(context, builder, sig, args):
        f = _callee(builder, args[0], _VECT, [_PTR])
        v = builder.call(f, [builder.inttoptr(args[1], _PTR)])
        return context.make_tuple(builder, sig.return_type, [builder.extract_value(v, 0), builder.extract_value(v, 1)])

    return types.UniTuple(types.float64, 2)(types.int64, types.int64), codegen


if numba.config.DISABLE_JIT:
    # the kernels run as plain Python: the same Chipmunk functions through cffi
    _NAMES = dict(enumerate(FUNCTIONS))
    _FN_INDEX: dict[int, str] = {}

    def _lib_fn(fn: int):
        name = _FN_INDEX.get(int(fn))
        if name is None:
            table = function_table()
            _FN_INDEX.update({int(a): _NAMES[i] for i, a in enumerate(table)})
            name = _FN_INDEX[int(fn)]
        return getattr(lib, name), "cpSpace *" if name == "cpSpaceStep" else "cpBody *"

    def call_f(fn: int, obj: int, x: float) -> None:
        f, kind = _lib_fn(fn)
        f(ffi.cast(kind, int(obj)), float(x))

    def call_ff(fn: int, obj: int, x: float, y: float) -> None:
        f, kind = _lib_fn(fn)
        f(ffi.cast(kind, int(obj)), (float(x), float(y)))

    def get_f(fn: int, obj: int) -> float:
        f, kind = _lib_fn(fn)
        return f(ffi.cast(kind, int(obj)))

    def get_ff(fn: int, obj: int) -> tuple[float, float]:
        f, kind = _lib_fn(fn)
        v = f(ffi.cast(kind, int(obj)))
        return v.x, v.y

else:
    call_f, call_ff, get_f, get_ff = _call_f, _call_ff, _get_f, _get_ff


# ---------------------------------------------------------------------- self-test
@numba.njit(cache=True)
def _exercise(fn: np.ndarray, space: int, body: int, values: np.ndarray, out: np.ndarray) -> None:
    call_f(fn[SET_ANGLE], body, values[0])
    call_ff(fn[SET_POSITION], body, values[1], values[2])
    call_ff(fn[SET_VELOCITY], body, values[3], values[4])
    call_f(fn[SET_SPIN], body, values[5])
    call_f(fn[SET_TORQUE], body, values[6])
    call_f(fn[SPACE_STEP], space, values[7])
    out[0] = get_f(fn[GET_ANGLE], body)
    out[1], out[2] = get_ff(fn[GET_POSITION], body)
    out[3], out[4] = get_ff(fn[GET_VELOCITY], body)
    out[5] = get_f(fn[GET_SPIN], body)


def _world() -> tuple[pymunk.Space, pymunk.Body]:
    space = pymunk.Space()
    space.gravity = (0.3, -9.81)
    body = pymunk.Body(0.7, 0.011)
    body.center_of_gravity = (0.13, -0.02)  # off the origin: SetAngle and SetPosition then interact
    space.add(body, pymunk.PivotJoint(space.static_body, body, (0.4, 0.0), (-0.2, 0.0)))
    return space, body


def self_test() -> None:
    """Check, on a throw-away world, that the compiled calls and pymunk's own API give the same
    bits; raise ImportError naming what differs (a pymunk release that changed its internals)."""
    values = np.array([0.7312, 1.1, -0.3, 0.25, -1.75, 3.2, 0.04, 0.0025])
    try:
        space, body = _world()
        out = np.empty(6)
        _exercise(function_table(), address(space), address(body), values, out)
        ref_space, ref = _world()
        ref.angle = values[0]
        ref.position = (values[1], values[2])
        ref.velocity = (values[3], values[4])
        ref.angular_velocity = values[5]
        ref.torque = values[6]
        ref_space.step(values[7])
        expected = np.array([ref.angle, *ref.position, *ref.velocity, ref.angular_velocity])
    except Exception as exc:  # noqa: BLE001 -- any failure here means the internals moved
        raise ImportError(
            f"cdra_gym cannot call pymunk {pymunk.version}'s Chipmunk functions from its compiled plant "
            f"({type(exc).__name__}: {exc}); it was checked with pymunk {', '.join(PYMUNK_VERSIONS)}x"
        ) from exc
    if out.tobytes() != expected.tobytes():
        raise ImportError(
            f"cdra_gym's compiled calls into pymunk {pymunk.version}'s Chipmunk differ from pymunk's own API "
            f"(angle, position, velocity, spin after a step: {out.tolist()} against {expected.tolist()}); "
            f"it was checked with pymunk {', '.join(PYMUNK_VERSIONS)}x"
        )


_jitcache.refresh(__name__)  # a cache compiled from other kernel sources is flushed (see _jitcache)
