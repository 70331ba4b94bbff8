"""
LLVM IR for vector code over a group of seeds: values, loads and stores, per-lane functions.

:class:`Vector` is one quantity of a group's seeds, whose arithmetic emits the
instruction, so that the core's own functions (the solve, the exp's
polynomial) emit vector code when called on it; :class:`Group` loads and
stores a group's entries of an array whose last axis is the seeds'. The
functions below are the kernels' per-seed operations on every lane: exp
(jit.exp's operations), |x|, isfinite, clip, a table's count below a value
and its lookup. Every operation is correctly rounded: no fused multiply-add,
no fast-math flags. :mod:`.lanes` builds the estimators' steps from them.
"""
from __future__ import annotations

import math

# jit first: it sets numba's cache (NUMBA_CACHE_DIR, its locator) before numba is imported.
from . import jit
from ..core import fpmath
from llvmlite import ir  # noqa: I100, I201
from numba.core import cgutils, types  # noqa: I100


def _instruction(name: str, reflected: bool = False):
    """Return the operator method emitting IR instruction ``name`` (other first if reflected)."""
    def method(self, other):
        left, right = self.value, self._lanes(other)
        if reflected:
            left, right = right, left
        return Vector(self.builder, getattr(self.builder, name)(left, right))
    return method


class Vector:
    """Seeds' values of one quantity, in IR: arithmetic emits the instruction."""

    __slots__ = ('builder', 'value')

    def __init__(self, builder, value):
        self.builder, self.value = builder, value

    def _lanes(self, other):
        """Return other's IR value; a float constant is put in every lane."""
        if isinstance(other, Vector):
            return other.value
        return self.value.type([float(other)] * self.value.type.count)

    __add__, __radd__ = _instruction('fadd'), _instruction('fadd', reflected=True)
    __sub__, __rsub__ = _instruction('fsub'), _instruction('fsub', reflected=True)
    __mul__, __rmul__ = _instruction('fmul'), _instruction('fmul', reflected=True)
    __truediv__ = _instruction('fdiv')


class VectorOps:
    """The ``ops`` of :func:`_ldl_loop` for :class:`Vector` values."""

    def __init__(self, builder, vector_type):
        self.builder, self.type = builder, vector_type

    def reciprocal_positive(self, s):
        """1 / s where s > 0, else NaN (elementwise.reciprocal_positive, per seed)."""
        inverse = self.builder.fdiv(self.type([1.0] * self.type.count), s.value)
        positive = self.builder.fcmp_ordered('>', s.value, self.type(None))
        nan = self.type([float('nan')] * self.type.count)
        return Vector(self.builder, self.builder.select(positive, inverse, nan))


class Group:
    """Load and store ``width`` consecutive seeds of an array's entry (the seeds' axis last)."""

    def __init__(self, context, builder, arg_types, args, vector_type, b):
        self.context, self.builder, self.type, self.b = context, builder, vector_type, b
        self.arrays = {}
        for ty, value in zip(arg_types, args):
            if isinstance(ty, types.Array):
                self.arrays[value] = (ty, context.make_array(ty)(context, builder, value))

    def _pointer(self, array, inds, last=True):
        ty, ary = self.arrays[array]
        intp = self.b.type
        inds = [ir.Constant(intp, i) if isinstance(i, int) else i for i in inds]
        pointer = cgutils.get_item_pointer2(
            self.context, self.builder, data=ary.data,
            shape=cgutils.unpack_tuple(self.builder, ary.shape, ty.ndim),
            strides=cgutils.unpack_tuple(self.builder, ary.strides, ty.ndim),
            layout=ty.layout, inds=inds + [self.b] if last else inds)
        return pointer if not last else self.builder.bitcast(pointer, self.type.as_pointer())

    def length(self, array):
        """Return the length of a 1-d array, an IR intp."""
        ty, ary = self.arrays[array]
        return cgutils.unpack_tuple(self.builder, ary.shape, ty.ndim)[0]

    def load(self, array, *inds) -> Vector:
        """Return the group's seeds of array[inds..., b:b + width]."""
        return Vector(self.builder, self.builder.load(self._pointer(array, list(inds)), align=8))

    def store(self, vector: Vector, array, *inds) -> None:
        """Set array[inds..., b:b + width] to the vector."""
        self.builder.store(vector.value, self._pointer(array, list(inds)), align=8)

    def splat(self, array, *inds) -> Vector:
        """Return array[inds] (one entry, the same for every seed) in every lane."""
        one = self.builder.load(self._pointer(array, list(inds), last=False))
        return Vector(self.builder, self.splat_value(one))

    def splat_value(self, one):
        """Return the IR float ``one`` in every lane."""
        lanes = self.builder.insert_element(self.type(None), one, ir.Constant(ir.IntType(32), 0))
        mask = ir.Constant(ir.VectorType(ir.IntType(32), self.type.count), [0] * self.type.count)
        return self.builder.shuffle_vector(lanes, self.type(None), mask)


def count_below(group: Group, table, a):
    """Return per lane how many entries of the ascending table are < a (np.searchsorted)."""
    # Entry by entry, until no lane is above the entry (kernel_estimators._count_below).
    builder = group.builder
    width = group.type.count
    counts_type = ir.VectorType(ir.IntType(64), width)
    intp = group.b.type
    size = group.length(table)
    head = builder.append_basic_block('count.head')
    body = builder.append_basic_block('count.body')
    end = builder.append_basic_block('count.end')
    start = builder.block
    builder.branch(head)
    builder.position_at_end(head)
    t = builder.phi(intp)
    counts = builder.phi(counts_type)
    t.add_incoming(ir.Constant(intp, 0), start)
    counts.add_incoming(counts_type(None), start)
    builder.cbranch(builder.icmp_signed('<', t, size), body, end)
    builder.position_at_end(body)
    limit = group.splat_value(builder.load(group._pointer(table, [t], last=False)))
    hit = builder.fcmp_ordered('<', limit, a)
    more = builder.add(counts, builder.zext(hit, counts_type))
    any_hit = builder.icmp_unsigned('!=', builder.bitcast(hit, ir.IntType(width)),
                                    ir.Constant(ir.IntType(width), 0))
    t_next = builder.add(t, ir.Constant(intp, 1))
    t.add_incoming(t_next, builder.block)
    counts.add_incoming(more, builder.block)
    builder.cbranch(any_hit, head, end)
    builder.position_at_end(end)
    result = builder.phi(counts_type)
    result.add_incoming(counts, head)
    result.add_incoming(more, body)
    return result


def gathered(group: Group, table, index) -> Vector:
    """Return table[index[lane]] in every lane (index a vector of int64)."""
    builder = group.builder
    out = group.type(None)
    for lane in range(group.type.count):
        at = ir.Constant(ir.IntType(32), lane)
        i = builder.extract_element(index, at)
        value = builder.load(group._pointer(table, [i], last=False))
        out = builder.insert_element(out, value, at)
    return Vector(builder, out)


def finite(x: Vector):
    """Return the lanes where x is finite, as math.isfinite: |x| < inf, NaN false."""
    return x.builder.fcmp_ordered('<', fabs(x).value, x._lanes(math.inf))


def fabs(x: Vector) -> Vector:
    """|x| per lane (abs: the sign bit cleared)."""
    ty = x.value.type
    fabs = cgutils.get_or_insert_function(x.builder.module, ir.FunctionType(ty, [ty]),
                                          f'llvm.fabs.v{ty.count}f64')
    return Vector(x.builder, x.builder.call(fabs, [x.value]))


def clip(builder, x, lo, hi):
    """jit.clip per lane: lo if x < lo else (hi if x > hi else x); NaN stays NaN."""
    above = builder.select(builder.fcmp_ordered('>', x, hi), hi, x)
    return builder.select(builder.fcmp_ordered('<', x, lo), lo, above)


def per_size(builder, n, largest: int, emit) -> None:
    """Emit ``emit(size)`` for each size 1 .. largest, run as the runtime n selects."""
    end = builder.append_basic_block('done')
    switch = builder.switch(n, end)
    for size in range(1, largest + 1):
        block = builder.append_basic_block(f'n{size}')
        switch.add_case(ir.Constant(n.type, size), block)
        with builder.goto_block(block):
            emit(size)
            builder.branch(end)
    builder.position_at_end(end)


def exp(x: Vector) -> Vector:
    """Return jit.exp of every lane of x (fpmath.exp's operations)."""
    builder, ty = x.builder, x.value.type
    count = ty.count
    inside = builder.and_(builder.fcmp_ordered('>=', x.value, x._lanes(fpmath._LOW)),
                          builder.fcmp_ordered('<=', x.value, x._lanes(fpmath._HIGH)))
    xc = Vector(builder, builder.select(inside, x.value, ty(None)))
    floor = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ty, [ty]),
                                           f'llvm.floor.v{count}f64')
    n = Vector(builder, builder.call(floor, [(xc * fpmath._INV_LN2 + 0.5).value]))
    r = (xc - n * fpmath._LN2_HI) - n * fpmath._LN2_LO
    bits = ir.VectorType(ir.IntType(64), count)
    power = builder.bitcast((n + jit._POW2_SHIFT).value, bits)
    power = builder.shl(builder.sub(power, bits([jit._POW2_BITS] * count)), bits([52] * count))
    y = fpmath.polynomial(r) * Vector(builder, builder.bitcast(power, ty))
    outside = builder.select(builder.fcmp_ordered('<', x.value, ty(None)), ty(None),
                             x._lanes(float('inf')))
    outside = builder.select(builder.fcmp_unordered('uno', x.value, x.value), x.value, outside)
    return Vector(builder, builder.select(inside, y.value, outside))
