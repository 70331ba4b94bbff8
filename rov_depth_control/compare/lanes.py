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
values whose arithmetic emits the instruction (:class:`.vector_ir.Vector`); the rest are
the kernel's loops' operations (kernel_estimators.estimate), entry by entry.
Every operation is correctly rounded and in the same order (no fused
multiply-add, no fast-math flags), so each seed gets the core's bits. One
intrinsic serves every n up to :data:`MAX_UNKNOWNS` (a switch on n); the
kernel's loops take larger networks.
"""
from __future__ import annotations

import math

# jit first: it sets numba's cache (NUMBA_CACHE_DIR, its locator) before numba is imported.
from .jit import inline
from ..core.normal_equations import _ldl_loop
from llvmlite import ir  # noqa: I100, I201
from numba.core import cgutils, types  # noqa: I100
from numba.extending import intrinsic  # noqa: I100

from .vector_ir import (clip, count_below, exp, fabs, finite, gathered, Group,  # noqa: I100
                        per_size, Vector, VectorOps)

# Systems of up to this many unknowns are emitted (the paper's RBF network has 7);
# each size adds to the kernels' first compile.
MAX_UNKNOWNS = 8
# Seeds per group: two AVX2 registers of 4 float64, two independent chains per operation.
WIDTH = 8
_VECTOR = ir.VectorType(ir.DoubleType(), WIDTH)


def _entries(n: int):
    """Return the window sums' entries the solve reads: G^T G's lower triangle, G^T f."""
    return [(i, c) for i in range(n) for c in [*range(i + 1), n]]


def _trained(group: Group, n, slot, window, rows, entering, normal, reg):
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
                    total = Vector(builder, builder.load(sums[i, c])) + row[i] * row[c]
                    builder.store(total.value, sums[i, c])
            for i, c in entries:
                group.store(Vector(builder, builder.load(sums[i, c])), normal, i, c)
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
    return _ldl_loop(VectorOps(builder, group.type), a, [group.load(normal, i, n)
                                                         for i in range(n)])


def _emit_pinv(group: Group, n, slot, window, sigma, target, total, centers, k, rows,
               normal, reg, weights, w_limit, check, d_hat):
    """Emit Alg. 3's whole step for the group (kernel_estimators.estimate, est_id 3)."""
    builder = group.builder
    zero = group.type(None)
    phi, tg, ok = _masked_features(group, n, sigma, target, total, centers, k)
    x = _trained(group, n, slot, window, rows, phi + [tg], normal, reg)
    # The solution is the new weights where all its entries are finite: x * 0.0 is
    # 0 for a finite x and NaN otherwise, so one sum tells.
    sum_zero = Vector(builder, zero)
    for xi in x:
        sum_zero = sum_zero + xi * 0.0
    group.store(sum_zero, check)
    solved = builder.fcmp_ordered('==', sum_zero.value, zero)
    w = [Vector(builder, builder.select(solved, xi.value, group.load(weights, i).value))
         for i, xi in enumerate(x)]
    _store_estimate(group, w, phi, ok, weights, w_limit, d_hat)


def _store_estimate(group: Group, w, phi, ok, weights, w_limit, d_hat):
    """Clip the new weights w into weights; d_hat = w . phi, NaN where the sample is not."""
    builder = group.builder
    zero, nan = group.type(None), group.type([math.nan] * group.type.count)
    lo, hi = builder.fneg(w_limit), w_limit  # jit.clip(w, -w_limit, w_limit)
    estimate = Vector(builder, zero)
    for i, (wi, p) in enumerate(zip(w, phi)):
        wi = Vector(builder, clip(builder, wi.value, group.splat_value(lo),
                                  group.splat_value(hi)))
        group.store(wi, weights, i)
        estimate = estimate + wi * p
    group.store(Vector(builder, builder.select(ok, estimate.value, nan)), d_hat)


def _masked(group: Group, phi, target, total):
    """Return the features, the target and the finite lanes; zeros where not finite."""
    builder = group.builder
    zero = group.type(None)
    tot = group.load(total)
    for p in phi:
        tot = tot + p
    # A sample that is not finite is trained on as a zero sample: nothing changes.
    ok = finite(tot)
    phi = [Vector(builder, builder.select(ok, p.value, zero)) for p in phi]
    return phi, Vector(builder, builder.select(ok, group.load(target).value, zero)), ok


def _masked_features(group: Group, n, sigma, target, total, centers, k):
    """Return Eq. 11's features, the target and the finite lanes (:func:`_masked`)."""
    return _masked(group, _features(group, n, group.load(sigma), centers, k), target, total)


def _emit_gd(group: Group, phi, tg, ok, weights, r_limits, q_pow, r_stop, least, w_limit,
             d_hat):
    """Emit Algs. 1-2's step in closed form on the masked features phi (estimate, est_id 1, 2)."""
    builder = group.builder
    zero = group.type(None)
    w = [group.load(weights, i) for i in range(len(phi))]
    norm2, fit = Vector(builder, zero), Vector(builder, zero)
    for p, wi in zip(phi, w):
        norm2 = norm2 + p * p
        fit = fit + wi * p
    # The normalized inner loop of Algs. 1-2 in closed form: n iterations leave q^n r0.
    r0 = tg - fit
    a = fabs(r0).value
    count = count_below(group, r_limits, a)
    least_lanes = group.splat_value(least)
    big = builder.fcmp_ordered('>', norm2.value, least_lanes)
    use = builder.and_(builder.and_(builder.fcmp_ordered('>', a, group.splat_value(r_stop)),
                                    ok), big)
    count = builder.select(use, count, count.type(None))
    q = gathered(group, q_pow, count)
    denominator = Vector(builder, builder.select(big, norm2.value, least_lanes))
    gain = (1.0 - q) * r0 / denominator
    _store_estimate(group, [wi + gain * p for wi, p in zip(w, phi)], phi, ok, weights,
                    w_limit, d_hat)


def _features(group: Group, n, s: Vector, centers, k):
    """Return Eq. 11's n features exp(k (s - c_i)^2) of the group's seeds."""
    k_lanes = Vector(group.builder, group.splat_value(k))
    out = []
    for i in range(n):
        d = s - group.splat(centers, i)
        out.append(exp(k_lanes * d * d))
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
        group = Group(context, builder, signature.args, args, _VECTOR, b_v)
        per_size(builder, n_v, MAX_UNKNOWNS, lambda size: _emit_pinv(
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
        group = Group(context, builder, signature.args, args, _VECTOR, b_v)

        def emit(size):
            masked = _masked_features(group, size, sigma_v, target_v, total_v, centers_v, k_v)
            _emit_gd(group, *masked, *rest)
        per_size(builder, n_v, MAX_UNKNOWNS, emit)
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
        group = Group(context, builder, signature.args, args, _VECTOR, b_v)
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
