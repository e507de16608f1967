"""Small vectors and matrices held by value in the kernels: no heap allocation.

A 3-vector built with :func:`vec3` (a quaternion with :func:`vec4`, a 3x3 matrix with
:func:`mat3`) is, inside a kernel, a fixed-size value like a float: numba keeps it in
registers and never calls its allocator, where ``np.array((a, b, c))`` allocates on the
heap (about 18 ns with its release, a tick's largest overhead). The values read like
arrays: ``a + b``, ``k * a``, ``a / s``, ``-a``, ``a[i]``, ``M[r, c]``, ``M[r]``,
``q[1:]``, ``M.T``, ``a.ravel()``, ``a.copy()``, ``out[0:3] = a``, and the same operators
with a small array on either side. Returned to Python, a value becomes an ndarray.

With ``ARMSERVO_NO_JIT=1`` the constructors return ndarrays: the kernels run unchanged.
"""

from __future__ import annotations

import operator

import numpy as np

from armservo._jit import JIT_ENABLED

__all__ = ["vec3", "vec4", "mat3", "eye3", "vec3_of", "vec4_of", "mat3_of", "quat", "array_of"]


def vec3(a: float, b: float, c: float) -> np.ndarray:
    """The 3-vector ``(a, b, c)``."""
    return np.array((a, b, c), dtype=np.float64)


def vec4(a: float, b: float, c: float, d: float) -> np.ndarray:
    """The 4-vector ``(a, b, c, d)`` (a quaternion ``(q0, qv)``)."""
    return np.array((a, b, c, d), dtype=np.float64)


def mat3(r0, r1, r2) -> np.ndarray:
    """The 3x3 matrix of the rows ``r0, r1, r2`` (3-vectors)."""
    return np.array((r0, r1, r2), dtype=np.float64)


def quat(q0: float, qv) -> np.ndarray:
    """The quaternion ``(q0, qv)`` of a scalar and a 3-vector."""
    return np.array((q0, qv[0], qv[1], qv[2]), dtype=np.float64)


def eye3() -> np.ndarray:
    """The 3x3 identity."""
    return np.eye(3)


def vec3_of(x) -> np.ndarray:
    """The first three elements of ``x`` (an array or a value) as a 3-vector."""
    return np.array((x[0], x[1], x[2]), dtype=np.float64)


def vec4_of(x) -> np.ndarray:
    """The first four elements of ``x`` as a 4-vector."""
    return np.array((x[0], x[1], x[2], x[3]), dtype=np.float64)


def mat3_of(M) -> np.ndarray:
    """The top-left 3x3 block of ``M`` (an array or a value) as a 3x3 matrix."""
    return np.array(((M[0, 0], M[0, 1], M[0, 2]), (M[1, 0], M[1, 1], M[1, 2]),
                     (M[2, 0], M[2, 1], M[2, 2])), dtype=np.float64)


def array_of(x) -> np.ndarray:
    """``x`` (a value or an array) as a new ndarray (for LAPACK: this allocates)."""
    return np.array(x, dtype=np.float64)


if JIT_ENABLED:
    from numba import types
    from numba.core import cgutils
    from numba.core.imputils import lower_builtin
    from numba.core.typing.templates import AbstractTemplate, infer, signature
    from numba.extending import (
        box,
        intrinsic,
        make_attribute_wrapper,
        models,
        overload,
        overload_attribute,
        overload_method,
        register_jitable,
        register_model,
    )

    class Small(types.Type):
        """A float64 vector (n,) or matrix (r, c) held by value."""

        def __init__(self, shape: tuple[int, ...]):
            self.shape = tuple(shape)
            self.size = int(np.prod(shape))
            super().__init__(name=f"Small{self.shape}")

    @register_model(Small)
    class _SmallModel(models.StructModel):
        def __init__(self, dmm, fe_type):
            super().__init__(dmm, fe_type,
                             [("data", types.UniTuple(types.float64, fe_type.size))])

    make_attribute_wrapper(Small, "data", "data")

    def _value(context, builder, typ, data):
        s = cgutils.create_struct_proxy(typ)(context, builder)
        s.data = data
        return s._getvalue()

    def _elements(context, builder, typ, val, size):
        """The float64 elements of a value, or a scalar repeated ``size`` times."""
        if isinstance(typ, Small):
            data = cgutils.create_struct_proxy(typ)(context, builder, value=val).data
            return [builder.extract_value(data, i) for i in range(typ.size)]
        return [context.cast(builder, val, typ, types.float64)] * size

    def _packer(shape):
        """An intrinsic making the value of ``shape`` from a tuple of its numbers."""
        S = Small(shape)

        @intrinsic
        def pack(typingctx, tup):
            if not (isinstance(tup, types.BaseTuple) and len(tup) == S.size):
                return None

            def codegen(context, builder, sig, args):
                xs = [context.cast(builder, builder.extract_value(args[0], i), t,
                                   types.float64) for i, t in enumerate(sig.args[0])]
                return _value(context, builder, S, context.make_tuple(
                    builder, types.UniTuple(types.float64, S.size), xs))

            return S(tup), codegen

        return pack

    _pack = {s: _packer(s) for s in ((3,), (4,), (9,), (3, 3))}
    _pack3, _pack4, _pack33 = _pack[(3,)], _pack[(4,)], _pack[(3, 3)]

    def _binary(name):
        """An intrinsic applying the LLVM float instruction ``name`` elementwise."""

        @intrinsic
        def op(typingctx, a, b):
            S = a if isinstance(a, Small) else b
            if isinstance(a, Small) and isinstance(b, Small) and a.shape != b.shape:
                return None

            def codegen(context, builder, sig, args):
                xs = _elements(context, builder, sig.args[0], args[0], S.size)
                ys = _elements(context, builder, sig.args[1], args[1], S.size)
                out = [getattr(builder, name)(x, y) for x, y in zip(xs, ys, strict=True)]
                return _value(context, builder, S,
                              context.make_tuple(builder, types.UniTuple(types.float64,
                                                                         S.size), out))

            return S(a, b), codegen

        return op

    _ops = {operator.add: _binary("fadd"), operator.sub: _binary("fsub"),
            operator.mul: _binary("fmul"), operator.truediv: _binary("fdiv")}

    def _scalar(t) -> bool:
        return isinstance(t, (types.Float, types.Integer, types.Boolean))

    @register_jitable
    def _load3(a):
        if a.shape[0] != 3:  # numpy would not broadcast it either
            raise ValueError("an operand of a 3-vector must have 3 elements")
        return _pack3((a[0], a[1], a[2]))

    @register_jitable
    def _load4(a):
        if a.shape[0] != 4:
            raise ValueError("an operand of a 4-vector must have 4 elements")
        return _pack4((a[0], a[1], a[2], a[3]))

    @register_jitable
    def _load33(a):
        if a.shape[0] != 3 or a.shape[1] != 3:
            raise ValueError("an operand of a 3x3 matrix must be 3x3")
        return _pack33((a[0, 0], a[0, 1], a[0, 2], a[1, 0], a[1, 1], a[1, 2],
                        a[2, 0], a[2, 1], a[2, 2]))

    def _load_impl(shape):
        """The function reading a small array of ``shape`` as a value."""
        return {(3,): _load3, (4,): _load4, (3, 3): _load33}[shape]

    def _binary_overload(op):
        fn = _ops[op]

        def impl(a, b):
            sa, sb = isinstance(a, Small), isinstance(b, Small)
            if sa and (sb or _scalar(b)) or sb and _scalar(a):
                return lambda a, b: fn(a, b)
            if sa and isinstance(b, types.Array) and b.ndim == len(a.shape):
                load = _load_impl(a.shape)
                return lambda a, b: fn(a, load(b))
            if sb and isinstance(a, types.Array) and a.ndim == len(b.shape):
                load = _load_impl(b.shape)
                return lambda a, b: fn(load(a), b)
            return None

        return impl

    for _op in _ops:
        overload(_op)(_binary_overload(_op))

    @overload(operator.neg)
    def _neg(a):
        if isinstance(a, Small):
            mul = _ops[operator.mul]
            return lambda a: mul(a, -1.0)
        return None

    @overload(operator.pos)
    def _pos(a):
        if isinstance(a, Small):
            return lambda a: a
        return None

    @overload(vec3)
    def _vec3(a, b, c):
        pack = _pack[(3,)]
        return lambda a, b, c: pack((a, b, c))

    @overload(vec4)
    def _vec4(a, b, c, d):
        pack = _pack[(4,)]
        return lambda a, b, c, d: pack((a, b, c, d))

    @overload(mat3)
    def _mat3(r0, r1, r2):
        pack = _pack[(3, 3)]
        return lambda r0, r1, r2: pack((r0[0], r0[1], r0[2], r1[0], r1[1], r1[2],
                                        r2[0], r2[1], r2[2]))

    @overload(vec3_of)
    def _vec3_of(x):
        return lambda x: _pack3((x[0], x[1], x[2]))

    @overload(vec4_of)
    def _vec4_of(x):
        return lambda x: _pack4((x[0], x[1], x[2], x[3]))

    @overload(mat3_of)
    def _mat3_of(M):
        return lambda M: _pack33((M[0, 0], M[0, 1], M[0, 2], M[1, 0], M[1, 1], M[1, 2],
                                  M[2, 0], M[2, 1], M[2, 2]))

    @overload(quat)
    def _quat(q0, qv):
        return lambda q0, qv: _pack4((q0, qv[0], qv[1], qv[2]))

    @overload(array_of)
    def _array_of(x):
        if isinstance(x, types.Array):
            return lambda x: x.astype(np.float64)
        if not isinstance(x, Small):
            return None
        shape = x.shape
        if len(shape) == 1:
            def impl(x):
                out = np.empty(shape[0])
                for j in range(shape[0]):
                    out[j] = x.data[j]
                return out

            return impl

        def impl2(x):
            out = np.empty((3, 3))
            for r in range(3):
                for c in range(3):
                    out[r, c] = x.data[3 * r + c]
            return out

        return impl2

    @overload(eye3)
    def _eye3():
        pack = _pack[(3, 3)]
        return lambda: pack((1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0))

    @overload(operator.getitem)
    def _getitem(a, i):
        if not isinstance(a, Small):
            return None
        if len(a.shape) == 1 and isinstance(i, types.Integer):
            return lambda a, i: a.data[i]
        if a.shape == (3, 3) and isinstance(i, types.Integer):
            pack = _pack[(3,)]
            return lambda a, i: pack((a.data[3 * i], a.data[3 * i + 1], a.data[3 * i + 2]))
        if a.shape == (3, 3) and isinstance(i, types.BaseTuple) and len(i) == 2 \
                and all(isinstance(x, types.Integer) for x in i):
            return lambda a, i: a.data[3 * i[0] + i[1]]
        if a.shape == (3, 3) and isinstance(i, types.BaseTuple) and len(i) == 2 \
                and isinstance(i[0], types.SliceType) and isinstance(i[1], types.Integer):
            pack = _pack[(3,)]

            def column(a, i):  # M[:, k]
                if i[0].indices(3) != (0, 3, 1):
                    raise IndexError("a 3x3 value takes M[:, k] only")
                k = i[1]
                return pack((a.data[k], a.data[3 + k], a.data[6 + k]))

            return column
        return None

    def _view_ndim(arr, idx) -> int:
        """The dimensions of ``arr[idx]``."""
        if isinstance(idx, types.Integer):
            return arr.ndim - 1
        if isinstance(idx, types.BaseTuple):
            return arr.ndim - sum(isinstance(x, types.Integer) for x in idx)
        return arr.ndim

    @overload(operator.setitem)
    def _setitem(arr, idx, v):
        if not (isinstance(arr, types.Array) and isinstance(v, Small)):
            return None
        nd, n = _view_ndim(arr, idx), v.size
        if nd == 1 and len(v.shape) == 1:
            def impl(arr, idx, v):
                view = arr[idx]
                if view.shape[0] != n:
                    raise ValueError("a small vector assigned to a view of another size")
                for j in range(n):
                    view[j] = v.data[j]

            return impl
        if nd == 2 and v.shape == (3, 3):
            def impl2(arr, idx, v):
                view = arr[idx]
                if view.shape[0] != 3 or view.shape[1] != 3:
                    raise ValueError("a 3x3 matrix assigned to a view of another shape")
                for r in range(3):
                    for c in range(3):
                        view[r, c] = v.data[3 * r + c]

            return impl2
        return None

    @infer
    class _StaticSlice(AbstractTemplate):
        """``q[1:]`` of a value: a constant slice of 3 or 4 elements."""

        key = "static_getitem"

        def generic(self, args, kws):
            a, idx = args
            if isinstance(a, Small) and len(a.shape) == 1 and isinstance(idx, slice):
                n = len(range(*idx.indices(a.size)))
                if n in (3, 4):
                    return signature(Small((n,)), *args)
            return None

    @lower_builtin("static_getitem", Small, types.SliceLiteral)
    def _static_slice(context, builder, sig, args):
        a, idx = args
        items = _elements(context, builder, sig.args[0], a, 0)[idx]
        return _value(context, builder, sig.return_type, context.make_tuple(
            builder, types.UniTuple(types.float64, len(items)), items))

    @overload_attribute(Small, "T")
    def _transpose(a):
        if a.shape != (3, 3):
            return None
        pack = _pack[(3, 3)]
        return lambda a: pack((a.data[0], a.data[3], a.data[6], a.data[1], a.data[4],
                               a.data[7], a.data[2], a.data[5], a.data[8]))

    @overload_attribute(Small, "shape")
    def _shape(a):
        shape = a.shape
        return lambda a: shape

    @overload_attribute(Small, "size")
    def _size(a):
        n = a.size
        return lambda a: n

    @overload_attribute(Small, "ndim")
    def _ndim(a):
        n = len(a.shape)
        return lambda a: n

    @overload(len)
    def _len(a):
        if isinstance(a, Small):
            n = a.shape[0]
            return lambda a: n
        return None

    @overload_method(Small, "copy")
    def _copy(a):
        return lambda a: a

    @overload_method(Small, "ravel")
    def _ravel(a):
        if len(a.shape) == 1:
            return lambda a: a
        pack = _pack[(a.size,)]
        return lambda a: pack(a.data)

    @box(Small)
    def _box(typ, val, c):
        from numba.np.arrayobj import make_array, populate_array

        ctx, b = c.context, c.builder
        arrty = types.Array(types.float64, len(typ.shape), "C")
        intp = ctx.get_value_type(types.intp)
        meminfo = ctx.nrt.meminfo_alloc_aligned_unchecked(b, size=intp(8 * typ.size),
                                                          align=32)
        res = cgutils.alloca_once_value(b, c.pyapi.get_null_object())
        with b.if_else(cgutils.is_null(b, meminfo), likely=False) as (failed, ok):
            with failed:
                c.pyapi.err_set_string("PyExc_MemoryError", "cannot box a small value")
            with ok:
                data = b.bitcast(ctx.nrt.meminfo_data(b, meminfo),
                                 ctx.get_value_type(types.float64).as_pointer())
                for i, x in enumerate(_elements(ctx, b, typ, val, 0)):
                    b.store(x, cgutils.gep_inbounds(b, data, i))
                strides = [8 * int(np.prod(typ.shape[k + 1:])) for k in range(len(typ.shape))]
                ary = make_array(arrty)(ctx, b)
                populate_array(ary, data=data, shape=[intp(n) for n in typ.shape],
                               strides=[intp(n) for n in strides], itemsize=intp(8),
                               meminfo=meminfo)
                b.store(c.box(arrty, ary._getvalue()), res)  # steals the reference
        return b.load(res)
