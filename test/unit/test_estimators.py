"""Each estimator on its own: learns a known disturbance, stays bounded, refuses garbage."""

import math

import numpy as np
from numpy.testing import assert_allclose
import pytest

from rov_depth_control.core import estimators as E, normal_equations
from rov_depth_control.core.estimator_base import EstimatorInput


def feed(est, n, d_of, dt=0.005):
    """Feed n samples of a slow heave motion with target f = d(t); return (d_hat, f) arrays."""
    out, want = [], []
    for k in range(n):
        t = k * dt
        z, z_dot = 0.5 * (1 - math.cos(0.314 * t)), 0.157 * math.sin(0.314 * t)
        sigma = 0.3 * math.sin(0.5 * t)
        f = d_of(t, z, z_dot)
        out.append(est.step(EstimatorInput(z, z_dot, sigma, f, thrust=0.0)))
        want.append(f)
    return np.array(out), np.array(want)


def drag(t, z, z_dot):
    return 250.0 * z_dot * abs(z_dot) - 2.0


@pytest.mark.parametrize('kind', ['perceptron', 'rbf_gd'])
def test_inner_loop_fits_each_sample_to_the_threshold(scenario, kind):
    # Algs. 1-2: after the inner loop e = (f - w.x)^2 / 2 <= threshold, so the
    # output on the training sample is within sqrt(2 * threshold) of f.
    est = E.make_estimator(kind, scenario)
    d_hat, f = feed(est, 2000, drag)
    assert np.all(np.abs(d_hat - f) <= math.sqrt(2 * scenario['train_threshold']) + 1e-12)


@pytest.mark.parametrize('kind', ['perceptron', 'rbf_gd', 'rbf_pinv'])
def test_estimate_predicts_the_next_sample_of_a_slow_disturbance(scenario, kind):
    # d_hat is used one control step later. The drag changes by at most
    # 2 c |z_dot| |dz_dot| ~ 2*250*0.157*(0.157*0.314*0.005) = 0.02 N per step,
    # so after the start-up the next-step error stays well under 0.1 N.
    est = E.make_estimator(kind, scenario)
    d_hat, f = feed(est, 4000, drag)
    err = np.abs(d_hat[:-1] - f[1:])[200:]
    assert err.max() < 0.1


def test_perceptron_learns_an_affine_disturbance_exactly(scenario):
    # d = 3 + 4 z - 5 z_dot lies in the perceptron's span (Eq. 5): the weights converge to it.
    # Inputs spread over the state space (persistent excitation), exact targets:
    # each inner loop projects w onto the sample's hyperplane (Kaczmarz), which
    # converges to the common solution; 2000 samples leave rounding-level error.
    est = E.make_estimator('perceptron', dict(scenario, train_threshold=1e-20))
    rng = np.random.default_rng(5)
    for z, z_dot in rng.uniform(-1, 1, (2000, 2)):
        est.step(EstimatorInput(z, z_dot, 0.0, 3 + 4 * z - 5 * z_dot))
    assert_allclose(est.weights, [3.0, 4.0, -5.0], atol=1e-6)


def test_pseudoinverse_solves_the_regularized_normal_equations(scenario):
    # Eq. 9 checked directly: w = (G^T G + phi G_c)^-1 G^T f over the window.
    v = dict(scenario, pinv_window=15)
    est = E.make_estimator('rbf_pinv', v)
    rng = np.random.default_rng(0)
    sig, f = rng.uniform(-0.8, 0.8, 40), rng.normal(0, 3, 40)
    for s_, f_ in zip(sig, f):
        est.step(EstimatorInput(0.0, 0.0, s_, f_))
    c = np.array(v['rbf_centers'])
    k = -0.5 / v['rbf_width'] ** 2
    G = np.exp(k * (sig[-15:, None] - c) ** 2)
    Gc = np.exp(k * (c[:, None] - c) ** 2)
    ridge = E._RIDGE * np.eye(len(c))  # the documented floor under phi G_c
    w = np.linalg.solve(G.T @ G + v['pinv_regularization'] * Gc + ridge, G.T @ f[-15:])
    # sliding sums (25 rows in and out) vs a fresh product: rounding only
    assert_allclose(est.weights, w, rtol=1e-8, atol=1e-9)


def _explicit_inner_loop(w, x, f, eta, threshold, cap):
    """Algs. 1-2 lines 13-16 as written (normalized rate), for reference."""
    w = np.array(w, float)
    n = 0
    while 0.5 * (f - w @ x) ** 2 > threshold and n < cap:
        w = w + eta * (f - w @ x) * x / (x @ x)
        n += 1
    return w, n


@pytest.mark.parametrize('eta', [0.1, 0.5, 1.0, 1.5, 1.9])
@pytest.mark.parametrize('cap', [3, 100])
def test_closed_form_equals_the_explicit_inner_loop(scenario, eta, cap):
    v = dict(scenario, learning_rate=eta, train_max_iterations=cap)
    rng = np.random.default_rng(int(eta * 10) + cap)
    for _ in range(50):
        est = E.make_estimator('perceptron', v)
        w0 = rng.normal(0, 2, 3)
        est.weights = list(w0)
        z, z_dot, f = rng.normal(0, 1), rng.normal(0, 0.3), rng.normal(0, 10)
        est.step(EstimatorInput(z, z_dot, 0.0, f))
        w_ref, n_ref = _explicit_inner_loop(w0, np.array([1.0, z, z_dot]), f, eta,
                                            v['train_threshold'], cap)
        assert est.last_iterations == n_ref
        assert_allclose(est.weights, w_ref, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize('kind', ['perceptron', 'rbf_gd', 'rbf_pinv'])
def test_non_finite_input_is_not_learned_from(scenario, kind):
    est = E.make_estimator(kind, scenario)
    feed(est, 100, drag)
    before = list(est.weights)
    for bad in (math.nan, math.inf, -math.inf):
        d_hat = est.step(EstimatorInput(0.1, bad, bad, 1.0))
        assert math.isnan(d_hat)
        assert math.isnan(est.step(EstimatorInput(0.1, 0.1, 0.1, bad)))
    assert est.weights == before and est.rejected == 6


@pytest.mark.parametrize('kind', ['perceptron', 'rbf_gd', 'rbf_pinv'])
def test_weights_stay_bounded_on_absurd_targets(scenario, kind):
    est = E.make_estimator(kind, dict(scenario, weight_limit=100.0))
    rng = np.random.default_rng(1)
    for _ in range(300):
        est.step(EstimatorInput(0.0, 0.1, rng.uniform(-1, 1), rng.normal(0, 1e12)))
    assert np.all(np.abs(est.weights) <= 100.0)


def test_pseudoinverse_survives_rank_deficient_G(scenario):
    # Constant sigma: every row of G is the same, rank 1; with phi = 0 the normal
    # matrix is singular. The estimate must stay finite (minimum-norm fallback).
    for phi in (0.0, scenario['pinv_regularization']):
        est = E.make_estimator('rbf_pinv', dict(scenario, pinv_regularization=phi))
        outs = [est.step(EstimatorInput(0.0, 0.0, 0.2, 4.0)) for _ in range(50)]
        assert np.all(np.isfinite(outs))
        assert_allclose(outs[-1], 4.0, rtol=1e-3)


def test_reset_restores_initial_weights(scenario):
    for kind in E.ESTIMATORS:
        est = E.make_estimator(kind, scenario)
        feed(est, 50, drag)
        est.reset()
        assert all(w == 0.0 for w in est.weights)


def test_registry_refuses_unknown_names(scenario):
    with pytest.raises(ValueError, match="unknown estimator 'mlp'"):
        E.make_estimator('mlp', scenario)


@pytest.mark.parametrize('kind', list(E.ESTIMATORS))
def test_batch_equals_single_runs_bit_for_bit(scenario, kind):
    rng = np.random.default_rng(2)
    inputs = rng.normal(0, 1, (200, 3, 5))  # z, z_dot, sigma, f, the thrust
    batch = E.make_estimator(kind, scenario, batch=3)
    singles = [E.make_estimator(kind, scenario) for _ in range(3)]
    for row in inputs:
        out = batch.step(EstimatorInput(*row.T))
        for b, est in enumerate(singles):
            assert out[b] == est.step(EstimatorInput(*row[b]))


def test_ldl_solve_is_a_solve_and_the_same_bits_for_a_batch():
    from rov_depth_control.core.elementwise import ArrayOps, ScalarOps
    rng = np.random.default_rng(7)
    g = rng.random((50, 20, 7))
    a = g.transpose(0, 2, 1) @ g + 1e-3 * np.eye(7)  # G^T G + a ridge: well conditioned
    b = rng.random((50, 7))
    solve = normal_equations.ldl_solve
    batch = np.stack(solve(ArrayOps, [[a[:, i, j] for j in range(7)] for i in range(7)],
                           [b[:, i] for i in range(7)]), -1)
    # cond(a) < 250 here: both backward-stable solves agree to about cond * eps.
    np.testing.assert_allclose(batch, np.linalg.solve(a, b[..., None])[..., 0], rtol=1e-9)
    for k in (0, 17, 49):
        single = solve(ScalarOps, a[k].tolist(), b[k].tolist())
        assert single == batch[k].tolist()
    not_pd = -np.eye(3)
    assert all(math.isnan(x) for x in solve(ScalarOps, not_pd.tolist(), [1.0] * 3))


@pytest.mark.parametrize('n', [1, 2, 7, 9])
def test_the_written_out_float_solve_is_the_loops_bit_for_bit(n):
    from rov_depth_control.core.elementwise import ScalarOps
    rng = np.random.default_rng(n)
    for trial in range(300):
        g = rng.normal(0, 10.0 ** rng.integers(-4, 4), (n + 3, n))
        a = g.T @ g + 1e-9 * np.eye(n)
        if trial % 3 == 1:  # not symmetric, often not positive definite
            a += rng.normal(0, 1, (n, n))
        if trial % 5 == 2:
            a[rng.integers(n), rng.integers(n)] = rng.choice([np.nan, np.inf, 1e308])
        b = rng.normal(0, 1, n)
        loops = normal_equations.ldl_loop(ScalarOps, a.tolist(), b.tolist())
        written_out = normal_equations.ldl_solve(ScalarOps, a.tolist(), b.tolist())
        assert _bits(written_out) == _bits(loops)


def _bits(values):
    """Return the values' bytes, every NaN as one NaN."""
    # A NaN's sign is not the arithmetic's: CPython 3.11's specialized float
    # multiply propagates the other operand's NaN than its generic one does.
    x = np.array(values)
    return np.where(np.isnan(x), np.nan, x).tobytes()


def test_pseudoinverse_fallback_is_the_same_for_one_vehicle_and_a_batch(scenario):
    # Finite targets near the largest float (1.5e308) with sigma at a centre (a
    # feature near 1) overflow the window's sums G^T f (inf, then inf - inf): the
    # solve is not finite and the minimum-norm fallback answers, on the single
    # path's float sums as on the batch's arrays.
    rng = np.random.default_rng(5)
    batch = E.make_estimator('rbf_pinv', scenario, batch=2)
    singles = [E.make_estimator('rbf_pinv', scenario) for _ in range(2)]
    for k in range(60):
        big = 20 <= k < 25
        rows = np.column_stack([rng.normal(0, 0.1, 2), rng.normal(0, 0.1, 2),
                                rng.uniform(-0.05, 0.05, 2),
                                rng.uniform(0.9, 1.0, 2) * 1.5e308 if big else
                                rng.normal(0, 1.0, 2)])
        with np.errstate(all='ignore'):
            out = batch.step(EstimatorInput(*rows.T))
            for b, est in enumerate(singles):
                assert np.array(est.step(EstimatorInput(*rows[b]))).tobytes() == \
                    out[b].tobytes()
    assert batch.solver_failures > 0 and all(s.solver_failures > 0 for s in singles)
