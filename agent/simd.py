"""The window max-merge's row loop in 4-lane vectors (agent.pheromone.merge_window's fast path).

Numba leaves LLVM's SLP vectoriser off and its loop vectoriser unrolls by 16 cells, so a
window's row (27 cells at r_t 13) ran 16 cells in vectors and 11 one by one. ``merge_row``
emits the row as 4-cell vectors: ``floor(w / 4)`` chunks from the left, and one chunk ending at
the row's last cell, computed before the others and stored after them. That chunk overlaps the
last ones, which is harmless: each cell's result, max(dst, floored src), depends only on its own
inputs, so a cell written twice gets the same value twice. Each lane does the scalar loop's
operations in its order (no fused or reassociated arithmetic), so the grids are bit-identical.
``prefetch_row`` asks for a row's cache lines before the merge reaches it.
"""

from __future__ import annotations

from pherocom.agent.jit import cgutils, deferred, intrinsic, ir, types

LANES = 4
_F64x4 = deferred(lambda: ir.VectorType(ir.DoubleType(), LANES))


def _splat(builder, x):
    v = builder.insert_element(ir.Constant(_F64x4, ir.Undefined), x, ir.Constant(ir.IntType(32), 0))
    return builder.shuffle_vector(v, ir.Constant(_F64x4, ir.Undefined), ir.Constant(ir.VectorType(ir.IntType(32), LANES), [0] * LANES))


def _chunk_ptrs(builder, dptr, sptr, doff, soff, k):
    vp = _F64x4.as_pointer()
    return (builder.bitcast(builder.gep(dptr, [builder.add(doff, k)]), vp),
            builder.bitcast(builder.gep(sptr, [builder.add(soff, k)]), vp))


def _merged(builder, dp, sp, sc, inv, floor, avx):
    """max(d, s * sc * inv if s * sc > floor else 0) on one chunk, as merge_window's scalar loop."""
    d = builder.load(dp, align=8)
    v = builder.fmul(builder.load(sp, align=8), sc)
    nv = builder.select(builder.fcmp_ordered(">", v, floor), builder.fmul(v, inv), ir.Constant(_F64x4, 0.0))
    return _max(builder, nv, d, avx)


def _has_avx(context) -> bool:
    """Whether numba compiles for a CPU with AVX (the host's, or NUMBA_CPU_FEATURES)."""
    return "+avx" in getattr(context.codegen(), "_tm_features", "").split(",")


def _max(builder, a, b, avx):
    """a > b ? a : b per lane. vmaxpd is defined so (NaN and signed zeros included); as a select
    whose ``b`` was loaded from the address the result goes to, LLVM makes the store a masked
    store (vmaskmovpd), which halved the merge's speed on this box's AMD cores."""
    if not avx:
        return builder.select(builder.fcmp_ordered(">", a, b), a, b)
    fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(_F64x4, [_F64x4, _F64x4]),
                                        "llvm.x86.avx.max.pd.256")
    return builder.call(fn, [a, b])


@intrinsic
def merge_row(typingctx, dst, doff, src, soff, w, src_scale, inv, psi_min):
    """dst.flat[doff + j] = max(dst.flat[doff + j], floored src.flat[soff + j] * src_scale * inv)
    for j < w (w >= 4; dst, src: C-contiguous float64 arrays, distinct or disjoint rows)."""
    if not all(isinstance(a, types.Array) and a.dtype == types.float64 and a.layout == "C" for a in (dst, src)):
        return None

    def codegen(context, builder, sig, args):
        d_arr, doff_v, s_arr, soff_v, w_v, sc_v, inv_v, pmin_v = args
        dptr = context.make_array(sig.args[0])(context, builder, d_arr).data
        sptr = context.make_array(sig.args[2])(context, builder, s_arr).data
        sc, inv, floor = _splat(builder, sc_v), _splat(builder, inv_v), _splat(builder, pmin_v)
        last = builder.sub(w_v, ir.Constant(w_v.type, LANES))
        tail_d, tail_s = _chunk_ptrs(builder, dptr, sptr, doff_v, soff_v, last)
        avx = _has_avx(context)
        tail = _merged(builder, tail_d, tail_s, sc, inv, floor, avx)
        n = builder.ashr(w_v, ir.Constant(w_v.type, 2))
        with cgutils.for_range(builder, n) as loop:
            k = builder.shl(loop.index, ir.Constant(w_v.type, 2))
            dp, sp = _chunk_ptrs(builder, dptr, sptr, doff_v, soff_v, k)
            builder.store(_merged(builder, dp, sp, sc, inv, floor, avx), dp, align=8)
        builder.store(tail, tail_d, align=8)
        return context.get_dummy_value()

    return types.void(dst, types.intp, src, types.intp, types.intp, types.float64, types.float64,
                      types.float64), codegen


_LINE = 64  # bytes of a cache line


@intrinsic
def prefetch_row(typingctx, arr, off, w):
    """Ask the cache for the lines of ``arr.flat[off:off + w]`` (w >= 1), for writing: a hint that
    changes no value (a large team's grids are in DRAM, and a window's rows are short)."""
    if not (isinstance(arr, types.Array) and arr.layout == "C"):
        return None

    def codegen(context, builder, sig, args):
        a, off_v, w_v = args
        ptr = builder.bitcast(context.make_array(sig.args[0])(context, builder, a).data, ir.IntType(8).as_pointer())
        i32 = ir.IntType(32)
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [ptr.type, i32, i32, i32]),
                                            "llvm.prefetch.p0i8")
        size = context.get_abi_sizeof(context.get_data_type(sig.args[0].dtype))
        start = builder.mul(off_v, ir.Constant(off_v.type, size))
        nbytes = builder.mul(w_v, ir.Constant(w_v.type, size))
        last = builder.sub(nbytes, ir.Constant(nbytes.type, 1))
        end = builder.add(nbytes, ir.Constant(nbytes.type, _LINE - 1))  # a line more: the row may start mid-line
        with cgutils.for_range_slice(builder, ir.Constant(off_v.type, 0), end, ir.Constant(off_v.type, _LINE)) as (k, _):
            at = builder.add(start, builder.select(builder.icmp_signed("<", k, last), k, last))
            builder.call(fn, [builder.gep(ptr, [at]), ir.Constant(i32, 1), ir.Constant(i32, 3), ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return types.void(arr, types.intp, types.intp), codegen
