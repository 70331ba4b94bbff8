"""
Alg. 3's training step (Eqs. 9-10) as vector code over a group of seeds.

The kernel's seeds are innermost (an entry of every seed's window sums is one
row of an array). As loops over the seeds, each operation of the step is one
pass that stores and reloads its partial result: the window's 35 running sums
(n = 7), their recomputation at each wrap (20 slots of them) and the Cholesky
solve's ~100 chained operations. Here a group of ``width`` seeds does the
whole step in registers, as straight-line vector code.

The code is emitted into LLVM IR when the kernel compiles. The solve runs the
core's own :func:`~rov_depth_control.core.normal_equations._cholesky_loop` on
values whose arithmetic emits the instruction (:class:`_Vector`); the sums are
the kernel's loops' operations (kernel_estimators._pinv_train), entry by
entry. Every operation is correctly rounded and in the same order (no fused
multiply-add, no fast-math flags), so each seed gets the core's bits. One
intrinsic serves every n up to :data:`MAX_UNKNOWNS` (a switch on n); the
kernel's loops take larger systems.
"""

from __future__ import annotations

# jit first: it sets numba's cache (NUMBA_CACHE_DIR, its locator) before numba is imported.
from . import jit
from .jit import inline
from ..core import fpmath
from ..core.normal_equations import _cholesky_loop
from llvmlite import ir  # noqa: I100, I201
from numba.core import cgutils, types  # noqa: I100
from numba.extending import intrinsic  # noqa: I100

# Systems of up to this many unknowns are emitted (the paper's RBF network has 7);
# each size adds to the kernels' first compile.
MAX_UNKNOWNS = 8
# Seeds per group: two AVX2 registers of 4 float64, two independent chains per operation.
WIDTH = 8
_VECTOR = ir.VectorType(ir.DoubleType(), WIDTH)


class _Vector:
    """Seeds' values of one quantity, in IR: arithmetic emits the instruction."""

    __slots__ = ('builder', 'value')

    def __init__(self, builder, value):
        self.builder, self.value = builder, value

    def _lanes(self, other):
        """Return other's IR value; a float constant is put in every lane."""
        if isinstance(other, _Vector):
            return other.value
        return self.value.type([float(other)] * self.value.type.count)

    def __add__(self, other):
        return _Vector(self.builder, self.builder.fadd(self.value, self._lanes(other)))

    def __radd__(self, other):
        return _Vector(self.builder, self.builder.fadd(self._lanes(other), self.value))

    def __sub__(self, other):
        return _Vector(self.builder, self.builder.fsub(self.value, self._lanes(other)))

    def __mul__(self, other):
        return _Vector(self.builder, self.builder.fmul(self.value, self._lanes(other)))

    def __rmul__(self, other):
        return _Vector(self.builder, self.builder.fmul(self._lanes(other), self.value))

    def __truediv__(self, other):
        return _Vector(self.builder, self.builder.fdiv(self.value, self._lanes(other)))


class _VectorOps:
    """The ``ops`` of :func:`_cholesky_loop` for :class:`_Vector` values."""

    def __init__(self, builder, vector_type):
        self.builder, self.type = builder, vector_type
        self.sqrt = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(vector_type, [vector_type]),
            f'llvm.sqrt.v{vector_type.count}f64')

    def sqrt_positive(self, s):
        """sqrt(s) where s > 0, else NaN (elementwise.sqrt_positive, per seed)."""
        root = self.builder.call(self.sqrt, [s.value])
        positive = self.builder.fcmp_ordered('>', s.value, self.type(None))
        nan = self.type([float('nan')] * self.type.count)
        return _Vector(self.builder, self.builder.select(positive, root, nan))


class _Group:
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

    def load(self, array, *inds) -> _Vector:
        """Return the group's seeds of array[inds..., b:b + width]."""
        return _Vector(self.builder, self.builder.load(self._pointer(array, list(inds)), align=8))

    def store(self, vector: _Vector, array, *inds) -> None:
        """Set array[inds..., b:b + width] to the vector."""
        self.builder.store(vector.value, self._pointer(array, list(inds)), align=8)

    def splat(self, array, *inds) -> _Vector:
        """Return array[inds] (one entry, the same for every seed) in every lane."""
        one = self.builder.load(self._pointer(array, list(inds), last=False))
        return _Vector(self.builder, self.splat_value(one))

    def splat_value(self, one):
        """Return the IR float ``one`` in every lane."""
        lanes = self.builder.insert_element(self.type(None), one, ir.Constant(ir.IntType(32), 0))
        mask = ir.Constant(ir.VectorType(ir.IntType(32), self.type.count), [0] * self.type.count)
        return self.builder.shuffle_vector(lanes, self.type(None), mask)


def _entries(n: int):
    """Return the window sums' entries the solve reads: G^T G's lower triangle, G^T f."""
    return [(i, c) for i in range(n) for c in [*range(i + 1), n]]


def _emit_step(group: _Group, n, slot, window, rows, phi, target, normal, reg, low):
    """One training step of n weights (kernel_estimators._pinv_train) for the group."""
    builder = group.builder
    entering = [group.load(phi, i) for i in range(n)] + [group.load(target)]
    entries = _entries(n)
    wrapped = builder.icmp_signed('==', slot, ir.Constant(slot.type, 0))
    with builder.if_else(wrapped) as (wrap, replace):
        with wrap:  # every entry's sum over the slots, in slot order
            for i, x in enumerate(entering):
                group.store(x, rows, 0, i)
            sums = {}
            for i, c in entries:
                sums[i, c] = cgutils.alloca_once(builder, group.type)
                builder.store((entering[i] * entering[c]).value, sums[i, c])
            one = ir.Constant(slot.type, 1)
            with cgutils.for_range_slice(builder, one, window, one) as (q, _):
                row = [group.load(rows, q, i) for i in range(n + 1)]
                for i, c in entries:
                    total = _Vector(builder, builder.load(sums[i, c])) + row[i] * row[c]
                    builder.store(total.value, sums[i, c])
            for i, c in entries:
                group.store(_Vector(builder, builder.load(sums[i, c])), normal, i, c)
        with replace:  # the leaving row's products out, the entering row's in
            leaving = [group.load(rows, slot, i) for i in range(n + 1)]
            for i, c in entries:
                s = group.load(normal, i, c)
                group.store((s - leaving[i] * leaving[c]) + entering[i] * entering[c],
                            normal, i, c)
            for i, x in enumerate(entering):
                group.store(x, rows, slot, i)
    # normal_equations.cholesky_solve on normal[:, :n] + reg (Eq. 9), rhs normal[:, n]
    a = [[group.load(normal, i, j) + group.splat(reg, i, j) if j <= i else None
          for j in range(n)] for i in range(n)]
    x = _cholesky_loop(_VectorOps(builder, group.type), a, [group.load(normal, i, n)
                                                            for i in range(n)])
    for i in range(n):
        group.store(x[i], low, i, n)


def _per_size(builder, n, emit) -> None:
    """Emit ``emit(size)`` for each size 1 .. MAX_UNKNOWNS, run as the runtime n selects."""
    end = builder.append_basic_block('done')
    switch = builder.switch(n, end)
    for size in range(1, MAX_UNKNOWNS + 1):
        block = builder.append_basic_block(f'n{size}')
        switch.add_case(ir.Constant(n.type, size), block)
        with builder.goto_block(block):
            emit(size)
            builder.branch(end)
    builder.position_at_end(end)


def _exp(x: _Vector) -> _Vector:
    """jit.exp (fpmath.exp's operations) on every lane of x."""
    builder, ty = x.builder, x.value.type
    count = ty.count
    inside = builder.and_(builder.fcmp_ordered('>=', x.value, x._lanes(fpmath._LOW)),
                          builder.fcmp_ordered('<=', x.value, x._lanes(fpmath._HIGH)))
    xc = _Vector(builder, builder.select(inside, x.value, ty(None)))
    floor = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ty, [ty]),
                                           f'llvm.floor.v{count}f64')
    n = _Vector(builder, builder.call(floor, [(xc * fpmath._INV_LN2 + 0.5).value]))
    r = (xc - n * fpmath._LN2_HI) - n * fpmath._LN2_LO
    bits = ir.VectorType(ir.IntType(64), count)
    power = builder.bitcast((n + jit._POW2_SHIFT).value, bits)
    power = builder.shl(builder.sub(power, bits([jit._POW2_BITS] * count)), bits([52] * count))
    y = fpmath.polynomial(r) * _Vector(builder, builder.bitcast(power, ty))
    outside = builder.select(builder.fcmp_ordered('<', x.value, ty(None)), ty(None),
                             x._lanes(float('inf')))
    outside = builder.select(builder.fcmp_unordered('uno', x.value, x.value), x.value, outside)
    return _Vector(builder, builder.select(inside, y.value, outside))


def _emit_features(group: _Group, n, sigma, centers, k, phi):
    """Eq. 11's n features exp(k (sigma - c_i)^2) of the group's seeds, into phi[i]."""
    builder = group.builder
    s = group.load(sigma)
    k_lanes = _Vector(builder, group.splat_value(k))
    for i in range(n):
        d = s - group.splat(centers, i)
        group.store(_exp(k_lanes * d * d), phi, i)


@intrinsic
def features(typingctx, n, sigma, centers, k, phi, b):
    """
    Eq. 11 for the seeds b .. b + WIDTH - 1: phi[i] = exp(k (sigma - centers[i])^2).

    sigma (B,), centers (n,), k a float, phi (n, B); jit.exp's operations.
    n up to MAX_UNKNOWNS, else nothing is done. B: :func:`padded`.
    """
    sig = types.void(n, sigma, centers, k, phi, b)

    def codegen(context, builder, signature, args):
        n_v, sigma_v, centers_v, k_v, phi_v, b_v = args
        group = _Group(context, builder, signature.args, args, _VECTOR, b_v)
        _per_size(builder, n_v, lambda size: _emit_features(group, size, sigma_v, centers_v,
                                                            k_v, phi_v))
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def train(typingctx, n, slot, window, rows, phi, target, normal, reg, low, b):
    """
    Alg. 3's step for the seeds b .. b + WIDTH - 1: the window's sums, then their solve.

    rows (N, n + 1, B): the window; phi (n, B), target (B,): the entering
    sample, stored at ``slot``; normal (n, n + 1, B): the running sums (the
    lower triangle and the right-hand side are kept); reg (n, n); the
    solution goes to low[:, n]. n up to MAX_UNKNOWNS, else nothing is done.
    B: :func:`padded`.
    """
    sig = types.void(n, slot, window, rows, phi, target, normal, reg, low, b)

    def codegen(context, builder, signature, args):
        n_v, slot_v, window_v, *arrays, b_v = args
        group = _Group(context, builder, signature.args, args, _VECTOR, b_v)
        _per_size(builder, n_v, lambda size: _emit_step(group, size, slot_v, window_v,
                                                        *arrays))
        return context.get_dummy_value()

    return sig, codegen


@inline
def padded(n_lanes):
    """Return n_lanes rounded up to whole groups: the lanes of the arrays the groups use."""
    # The lanes beyond the seeds' hold finite values (zeros in, their results out),
    # which nothing reads back.
    return (n_lanes + WIDTH - 1) // WIDTH * WIDTH
