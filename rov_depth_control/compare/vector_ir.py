"""
LLVM IR for vector code over a group of seeds: values, loads and stores, per-lane functions.

:class:`Vector` is one quantity of a group's seeds, whose arithmetic emits the
instruction, so that the core's own functions (the solve, the exp's
polynomial) emit vector code when called on it; :class:`Group` loads and
stores a group's entries of an array whose last axis is the seeds'. The
functions below are the kernels' per-seed operations on every lane: exp
(the core's exp_with), |x|, isfinite, clip, a table's count below a value
and its lookup. Every operation is correctly rounded: no fused multiply-add,
no fast-math flags. :mod:`.lanes` builds the estimators' steps from them.
"""
from __future__ import annotations

import math

# jit first: it sets numba's cache (NUMBA_CACHE_DIR, its locator) before numba is imported.
from . import jit  # noqa: F401
from ..core import fpmath
from llvmlite import ir  # noqa: I100, I201
from numba.core import cgutils, types  # noqa: I100


def _instruction(name: str, reflected: bool = False):
    """Return the operator method emitting IR instruction ``name`` (other first if reflected)."""
    def method(self, other):
        vector = self._float() if name.startswith('f') else self
        left, right = vector.value, vector._lanes(other)
        if reflected:
            left, right = right, left
        return Vector(self.builder, getattr(self.builder, name)(left, right))
    return method


def _comparison(op: str):
    """Return the comparison method emitting ``fcmp_ordered(op)``: a mask (NaN: false)."""
    def method(self, other):
        return Vector(self.builder, self.builder.fcmp_ordered(op, self.value, self._lanes(other)))
    return method


class Vector:
    """
    Seeds' values of one quantity, in IR: arithmetic emits the instruction.

    A float vector, a mask (a comparison's result: ``&`` combines masks) or
    an integer vector (a table's index). The other operand may be a Vector, a
    Python number or an IR double (the same in every lane).
    """

    __slots__ = ('builder', 'value')

    def __init__(self, builder, value):
        self.builder, self.value = builder, value

    def _lanes(self, other):
        """Return other's IR value; a number or an IR double is put in every lane."""
        if isinstance(other, Vector):
            return other.value
        ty = self.value.type
        if isinstance(other, ir.Value):  # an IR double, e.g. a kernel's argument
            return splat(self.builder, other, ty.count)
        if isinstance(ty.element, ir.DoubleType):
            return ty([float(other)] * ty.count)
        return ty([int(other)] * ty.count)

    __add__, __radd__ = _instruction('fadd'), _instruction('fadd', reflected=True)
    __sub__, __rsub__ = _instruction('fsub'), _instruction('fsub', reflected=True)
    __mul__, __rmul__ = _instruction('fmul'), _instruction('fmul', reflected=True)
    __truediv__ = _instruction('fdiv')
    __rtruediv__ = _instruction('fdiv', reflected=True)
    __and__ = _instruction('and_')
    __gt__, __lt__ = _comparison('>'), _comparison('<')
    __ge__, __le__ = _comparison('>='), _comparison('<=')
    __eq__ = _comparison('==')
    __hash__ = None

    def __ne__(self, other):
        # Python's != of floats: true where either is NaN (unordered or not equal).
        return Vector(self.builder, self.builder.fcmp_unordered('!=', self.value,
                                                                self._lanes(other)))

    def _float(self) -> 'Vector':
        """Return this vector as floats (an integer vector converted, as int * 1.0)."""
        ty = self.value.type
        if isinstance(ty.element, ir.IntType) and ty.element.width > 1:
            doubles = ir.VectorType(ir.DoubleType(), ty.count)
            return Vector(self.builder, self.builder.sitofp(self.value, doubles))
        return self

    def __neg__(self):
        return Vector(self.builder, self.builder.fneg(self.value))

    def __abs__(self):
        return fabs(self)


def splat(builder, one, count: int):
    """Return the IR scalar ``one`` in every one of ``count`` lanes."""
    ty = ir.VectorType(one.type, count)
    lanes = builder.insert_element(ty(None), one, ir.Constant(ir.IntType(32), 0))
    mask = ir.Constant(ir.VectorType(ir.IntType(32), count), [0] * count)
    return builder.shuffle_vector(lanes, ty(None), mask)


class VectorOps:
    """
    The core's ``ops`` (core/elementwise.py) for :class:`Vector` values of a group of seeds.

    The core's estimators called with these emit their own operations as
    vector code: each lane computes what ArrayOps computes for its seed.
    Tables (count_below, lookup) are the kernel's array arguments (their ``array``).
    """

    def __init__(self, builder, vector_type, group=None):
        self.builder, self.type, self.group = builder, vector_type, group

    def _value(self, x, like):
        """Return x as an IR value of ``like``'s type (x a Vector or a number)."""
        return x.value if isinstance(x, Vector) else like._lanes(x)

    def reciprocal_positive(self, s):
        """1 / s where s > 0, else NaN (elementwise.reciprocal_positive, per seed)."""
        inverse = self.builder.fdiv(self.type([1.0] * self.type.count), s.value)
        positive = self.builder.fcmp_ordered('>', s.value, self.type(None))
        nan = self.type([float('nan')] * self.type.count)
        return Vector(self.builder, self.builder.select(positive, inverse, nan))

    def exp_all(self, xs):
        """[exp(x) for x in xs]."""
        return [exp(x) for x in xs]

    def isfinite(self, x):
        """Return a mask: the lanes whose x is finite."""
        return Vector(self.builder, finite(x))

    def where(self, cond, a, b):
        """Return a where cond, else b, per lane; a or b may be a number."""
        like = a if isinstance(a, Vector) else b
        return Vector(self.builder, self.builder.select(cond.value, self._value(a, like),
                                                        self._value(b, like)))

    def masked(self, mask, xs):
        """Each of xs where mask, else 0."""
        return [self.where(mask, x, 0.0) for x in xs]

    def all_of(self, *masks):
        """Return the lanes where every mask is true."""
        out = masks[0]
        for m in masks[1:]:
            out = out & m
        return out

    def count_false(self, mask):
        """0: a group keeps no count of rejected samples (the numpy engine does)."""
        return 0

    def clip(self, x, lo, hi):
        """Return x clipped to [lo, hi] per lane (np.clip; NaN stays NaN)."""
        return Vector(self.builder, clip(self.builder, x.value, self._value(lo, x),
                                         self._value(hi, x)))

    def clip_all(self, xs, lim):
        """Each of xs clipped to [-lim, lim] (NaN stays NaN)."""
        hi = lim if isinstance(lim, Vector) else Vector(self.builder, self.zeros(None)._lanes(lim))
        lo = -hi
        return [Vector(self.builder, clip(self.builder, x.value, lo.value, hi.value)) for x in xs]

    def count_below(self, table, a):
        """How many entries of the ascending table (an array argument) are < a, per lane."""
        return Vector(self.builder, count_below(self.group, table.array, a.value))

    def lookup(self, table, i):
        """table[i] per lane (table an array argument, i an integer vector)."""
        return gathered(self.group, table.array, i.value)

    def floor(self, x):
        """Return the largest whole number not above x, per lane (llvm.floor)."""
        ty = x.value.type
        floor = cgutils.get_or_insert_function(self.builder.module, ir.FunctionType(ty, [ty]),
                                               f'llvm.floor.v{ty.count}f64')
        return Vector(self.builder, self.builder.call(floor, [x.value]))

    def pow2(self, n):
        """Return 2^n per lane for whole n in [-1022, 1023], built from its bits (exact)."""
        builder, ty = self.builder, n.value.type
        bits = ir.VectorType(ir.IntType(64), ty.count)
        power = builder.bitcast((n + _POW2_SHIFT).value, bits)
        power = builder.shl(builder.sub(power, bits([_POW2_BITS] * ty.count)),
                            bits([52] * ty.count))
        return Vector(builder, builder.bitcast(power, ty))

    def ones(self, batch):
        return Vector(self.builder, self.type([1.0] * self.type.count))

    def zeros(self, batch):
        return Vector(self.builder, self.type(None))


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
        return splat(self.builder, one, self.type.count)


def count_below(group: Group, table, a):
    """Return per lane how many entries of the ascending table are < a (np.searchsorted)."""
    # Entry by entry, until no lane is above the entry: as many passes as the largest count.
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


def per_size(builder, n, largest: int, emit, smallest: int = 1) -> None:
    """Emit ``emit(size)`` for each size smallest .. largest, run as the runtime n selects."""
    end = builder.append_basic_block('done')
    switch = builder.switch(n, end)
    for size in range(smallest, largest + 1):
        block = builder.append_basic_block(f'n{size}')
        switch.add_case(ir.Constant(n.type, size), block)
        with builder.goto_block(block):
            emit(size)
            builder.branch(end)
    builder.position_at_end(end)


def exp(x: Vector) -> Vector:
    """Return fpmath.exp of every lane of x: the core's :func:`~..core.fpmath.exp_with`."""
    return fpmath.exp_with(VectorOps(x.builder, x.value.type), x)


# 2^52 + 1023: n + this is exact for an integer n in [-1022, 1023], and its low
# mantissa bits are then n + 1023, the biased exponent of 2^n.
_POW2_SHIFT = 4503599627371519.0
_POW2_BITS = 0x4330000000000000  # the bits of 2^52
