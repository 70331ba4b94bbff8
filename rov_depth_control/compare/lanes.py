"""
The RBF estimators' steps (Eq. 11, Algs. 1-3) as vector code over a group of seeds.

The kernel's seeds are innermost (an entry of every seed's window sums is one
row of an array). As loops over the seeds, each operation of a step is one
pass that stores and reloads its partial result: for the pseudoinverse (n = 7)
the seven features, the window's 35 running sums, their recomputation at each
wrap (20 slots of them), the LDL^T solve's ~230 chained operations and the
estimate. Here a group of ``WIDTH`` seeds does the whole step in registers, as
straight-line vector code: :func:`pinv_step` (Alg. 3) and :func:`gd_step`
(Algs. 1-2's closed form), each from the sample's sigma and target to the
clipped weights and d_hat.

The code is emitted into LLVM IR when the kernel compiles. The solve runs the
core's own :func:`~rov_depth_control.core.normal_equations._ldl_loop` and
the exp its polynomial (:func:`~rov_depth_control.core.fpmath.polynomial`) on
values whose arithmetic emits the instruction (:class:`_Vector`); the rest are
the kernel's loops' operations (kernel_estimators.estimate), entry by entry.
Every operation is correctly rounded and in the same order (no fused
multiply-add, no fast-math flags), so each seed gets the core's bits. One
intrinsic serves every n up to :data:`MAX_UNKNOWNS` (a switch on n); the
kernel's loops take larger networks.
"""
from __future__ import annotations

import math

# jit first: it sets numba's cache (NUMBA_CACHE_DIR, its locator) before numba is imported.
from . import jit
from .jit import inline
from ..core import fpmath
from ..core.normal_equations import _ldl_loop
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

    def __rsub__(self, other):
        return _Vector(self.builder, self.builder.fsub(self._lanes(other), self.value))

    def __mul__(self, other):
        return _Vector(self.builder, self.builder.fmul(self.value, self._lanes(other)))

    def __rmul__(self, other):
        return _Vector(self.builder, self.builder.fmul(self._lanes(other), self.value))

    def __truediv__(self, other):
        return _Vector(self.builder, self.builder.fdiv(self.value, self._lanes(other)))


class _VectorOps:
    """The ``ops`` of :func:`_ldl_loop` for :class:`_Vector` values."""

    def __init__(self, builder, vector_type):
        self.builder, self.type = builder, vector_type

    def reciprocal_positive(self, s):
        """1 / s where s > 0, else NaN (elementwise.reciprocal_positive, per seed)."""
        inverse = self.builder.fdiv(self.type([1.0] * self.type.count), s.value)
        positive = self.builder.fcmp_ordered('>', s.value, self.type(None))
        nan = self.type([float('nan')] * self.type.count)
        return _Vector(self.builder, self.builder.select(positive, inverse, nan))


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

    def length(self, array):
        """Return the length of a 1-d array, an IR intp."""
        ty, ary = self.arrays[array]
        return cgutils.unpack_tuple(self.builder, ary.shape, ty.ndim)[0]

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


def _trained(group: _Group, n, slot, window, rows, entering, normal, reg):
    """Return the solution of one training step of n weights (the window's sums, their solve)."""
    builder = group.builder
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
    # normal_equations.ldl_solve on normal[:, :n] + reg (Eq. 9), rhs normal[:, n]
    a = [[group.load(normal, i, j) + group.splat(reg, i, j) if j <= i else None
          for j in range(n)] for i in range(n)]
    return _ldl_loop(_VectorOps(builder, group.type), a, [group.load(normal, i, n)
                                                          for i in range(n)])


def _emit_pinv(group: _Group, n, slot, window, sigma, target, total, centers, k, rows,
               normal, reg, weights, w_limit, check, d_hat):
    """Emit Alg. 3's whole step for the group (kernel_estimators.estimate, est_id 3)."""
    builder = group.builder
    zero = group.type(None)
    phi, tg, ok = _masked_features(group, n, sigma, target, total, centers, k)
    x = _trained(group, n, slot, window, rows, phi + [tg], normal, reg)
    # The solution is the new weights where all its entries are finite: x * 0.0 is
    # 0 for a finite x and NaN otherwise, so one sum tells.
    sum_zero = _Vector(builder, zero)
    for xi in x:
        sum_zero = sum_zero + xi * 0.0
    group.store(sum_zero, check)
    solved = builder.fcmp_ordered('==', sum_zero.value, zero)
    w = [_Vector(builder, builder.select(solved, xi.value, group.load(weights, i).value))
         for i, xi in enumerate(x)]
    _store_estimate(group, w, phi, ok, weights, w_limit, d_hat)


def _store_estimate(group: _Group, w, phi, ok, weights, w_limit, d_hat):
    """Clip the new weights w into weights; d_hat = w . phi, NaN where the sample is not."""
    builder = group.builder
    zero, nan = group.type(None), group.type([math.nan] * group.type.count)
    lo, hi = builder.fneg(w_limit), w_limit  # jit.clip(w, -w_limit, w_limit)
    estimate = _Vector(builder, zero)
    for i, (wi, p) in enumerate(zip(w, phi)):
        wi = _Vector(builder, _clip(builder, wi.value, group.splat_value(lo),
                                    group.splat_value(hi)))
        group.store(wi, weights, i)
        estimate = estimate + wi * p
    group.store(_Vector(builder, builder.select(ok, estimate.value, nan)), d_hat)


def _masked(group: _Group, phi, target, total):
    """Return the features, the target and the finite lanes; zeros where not finite."""
    builder = group.builder
    zero = group.type(None)
    tot = group.load(total)
    for p in phi:
        tot = tot + p
    # A sample that is not finite is trained on as a zero sample: nothing changes.
    ok = _finite(tot)
    phi = [_Vector(builder, builder.select(ok, p.value, zero)) for p in phi]
    return phi, _Vector(builder, builder.select(ok, group.load(target).value, zero)), ok


def _masked_features(group: _Group, n, sigma, target, total, centers, k):
    """Return Eq. 11's features, the target and the finite lanes (:func:`_masked`)."""
    return _masked(group, _features(group, n, group.load(sigma), centers, k), target, total)


def _emit_gd(group: _Group, phi, tg, ok, weights, r_limits, q_pow, r_stop, least, w_limit,
             d_hat):
    """Emit Algs. 1-2's step in closed form on the masked features phi (estimate, est_id 1, 2)."""
    builder = group.builder
    zero = group.type(None)
    w = [group.load(weights, i) for i in range(len(phi))]
    norm2, fit = _Vector(builder, zero), _Vector(builder, zero)
    for p, wi in zip(phi, w):
        norm2 = norm2 + p * p
        fit = fit + wi * p
    # The normalized inner loop of Algs. 1-2 in closed form: n iterations leave q^n r0.
    r0 = tg - fit
    a = _abs(r0).value
    count = _count_below(group, r_limits, a)
    least_lanes = group.splat_value(least)
    big = builder.fcmp_ordered('>', norm2.value, least_lanes)
    use = builder.and_(builder.and_(builder.fcmp_ordered('>', a, group.splat_value(r_stop)),
                                    ok), big)
    count = builder.select(use, count, count.type(None))
    q = _gathered(group, q_pow, count)
    denominator = _Vector(builder, builder.select(big, norm2.value, least_lanes))
    gain = (1.0 - q) * r0 / denominator
    _store_estimate(group, [wi + gain * p for wi, p in zip(w, phi)], phi, ok, weights,
                    w_limit, d_hat)


def _count_below(group: _Group, table, a):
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


def _gathered(group: _Group, table, index) -> _Vector:
    """Return table[index[lane]] in every lane (index a vector of int64)."""
    builder = group.builder
    out = group.type(None)
    for lane in range(group.type.count):
        at = ir.Constant(ir.IntType(32), lane)
        i = builder.extract_element(index, at)
        value = builder.load(group._pointer(table, [i], last=False))
        out = builder.insert_element(out, value, at)
    return _Vector(builder, out)


def _finite(x: _Vector):
    """Return the lanes where x is finite (math.isfinite): |x| < inf, NaN false."""
    return x.builder.fcmp_ordered('<', _abs(x).value, x._lanes(math.inf))


def _abs(x: _Vector) -> _Vector:
    """|x| per lane (abs: the sign bit cleared)."""
    ty = x.value.type
    fabs = cgutils.get_or_insert_function(x.builder.module, ir.FunctionType(ty, [ty]),
                                          f'llvm.fabs.v{ty.count}f64')
    return _Vector(x.builder, x.builder.call(fabs, [x.value]))


def _clip(builder, x, lo, hi):
    """jit.clip per lane: lo if x < lo else (hi if x > hi else x); NaN stays NaN."""
    above = builder.select(builder.fcmp_ordered('>', x, hi), hi, x)
    return builder.select(builder.fcmp_ordered('<', x, lo), lo, above)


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


def _features(group: _Group, n, s: _Vector, centers, k):
    """Return Eq. 11's n features exp(k (s - c_i)^2) of the group's seeds."""
    k_lanes = _Vector(group.builder, group.splat_value(k))
    out = []
    for i in range(n):
        d = s - group.splat(centers, i)
        out.append(_exp(k_lanes * d * d))
    return out


@intrinsic
def pinv_step(typingctx, n, slot, window, sigma, target, total, centers, k, rows, normal, reg,
              weights, w_limit, check, d_hat, b):
    """
    Do Alg. 3's whole step for the seeds b .. b + WIDTH - 1 (kernel_estimators.estimate).

    sigma, target, total (B,): Eq. 5's sigma, the target, and the sample's sum
    so far (its finiteness test); centers (n,), k: Eq. 11. rows (N, n + 1, B):
    the window, the entering sample stored at ``slot``; normal (n, n + 1, B):
    the running sums (the lower triangle and the right-hand side); reg (n, n).
    weights (n, B): kept where the solution is not finite, then clipped to
    w_limit. Out: check (B,) 0 where the solution is finite; d_hat (B,) the
    estimate, NaN for a sample that is not finite. n up to MAX_UNKNOWNS, else
    nothing is done. B: :func:`padded`.
    """
    sig = types.void(n, slot, window, sigma, target, total, centers, k, rows, normal, reg,
                     weights, w_limit, check, d_hat, b)

    def codegen(context, builder, signature, args):
        n_v, slot_v, window_v, sigma_v, target_v, total_v, centers_v, k_v, *rest = args
        rows_v, normal_v, reg_v, weights_v, w_limit_v, check_v, d_hat_v, b_v = rest
        group = _Group(context, builder, signature.args, args, _VECTOR, b_v)
        _per_size(builder, n_v, lambda size: _emit_pinv(
            group, size, slot_v, window_v, sigma_v, target_v, total_v, centers_v, k_v, rows_v,
            normal_v, reg_v, weights_v, w_limit_v, check_v, d_hat_v))
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def gd_step(typingctx, n, sigma, target, total, centers, k, weights, r_limits, q_pow, r_stop,
            least, w_limit, d_hat, b):
    """
    Do the RBF network's step by gradient descent for the seeds b .. b + WIDTH - 1.

    kernel_estimators.estimate for est_id 2: Eq. 11's features of sigma, the
    closed form of Algs. 1-2's inner loop (r_limits, q_pow, r_stop, least: the
    estimator's tables and bounds), the weights (n, B) updated and clipped to
    w_limit; d_hat (B,) the estimate, NaN for a sample that is not finite. n
    up to MAX_UNKNOWNS, else nothing is done. B: :func:`padded`.
    """
    sig = types.void(n, sigma, target, total, centers, k, weights, r_limits, q_pow, r_stop,
                     least, w_limit, d_hat, b)

    def codegen(context, builder, signature, args):
        n_v, sigma_v, target_v, total_v, centers_v, k_v, *rest, b_v = args
        group = _Group(context, builder, signature.args, args, _VECTOR, b_v)

        def emit(size):
            masked = _masked_features(group, size, sigma_v, target_v, total_v, centers_v, k_v)
            _emit_gd(group, *masked, *rest)
        _per_size(builder, n_v, emit)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def perceptron_step(typingctx, phi, target, total, weights, r_limits, q_pow, r_stop, least,
                    w_limit, d_hat, b):
    """
    Do the perceptron's step (Alg. 1) for the seeds b .. b + WIDTH - 1.

    kernel_estimators.estimate for est_id 1: :func:`gd_step` on the features
    phi (3, B), the rows (1, z, z_dot), instead of Eq. 11's.
    """
    sig = types.void(phi, target, total, weights, r_limits, q_pow, r_stop, least, w_limit,
                     d_hat, b)

    def codegen(context, builder, signature, args):
        phi_v, target_v, total_v, *rest, b_v = args
        group = _Group(context, builder, signature.args, args, _VECTOR, b_v)
        features = [group.load(phi_v, i) for i in range(3)]
        _emit_gd(group, *_masked(group, features, target_v, total_v), *rest)
        return context.get_dummy_value()

    return sig, codegen


@inline
def padded(n_lanes):
    """Return n_lanes rounded up to whole groups: the lanes of the arrays the groups use."""
    # The lanes beyond the seeds' hold finite values (zeros in, their results out),
    # which nothing reads back.
    return (n_lanes + WIDTH - 1) // WIDTH * WIDTH
