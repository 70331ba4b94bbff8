"""
Equal tuning (core/tuning.py): every law's default gains put its poles at -lambda.

Each characteristic polynomial below is derived here from the law's equation
on the nominal linear model m z_ddot = u (drag and F_ext as inputs, the
reference a constant), independently of core/tuning.py, and compared with
(s + lambda)^n. The coefficients are sums and products of the gains, exact to
a few ulps (rtol 1e-12); the roots of a triple root are only as accurate as
eps^(1/3) relative (about 1e-5), hence their tolerance.
"""

import numpy as np
from numpy.testing import assert_allclose
import pytest

from rov_depth_control.core import ardusub, law, tuning
from rov_depth_control.core.trajectory import Reference


def binomial(lam, n):
    """Coefficients of (s + lam)^n, highest power first."""
    return np.poly(np.full(n, -lam))


def fl_polynomial(v):
    # Eq. 4: m e'' = -m (2 lam e' + lam^2 e): s^2 + 2 lam s + lam^2.
    lam = v['lambda']
    return np.array([1.0, 2 * lam, lam * lam])


def sliding_mode_polynomial(v):
    # Inside the layer: m e'' = -m lam e' - (K / phi)(e' + lam e).
    m, lam = v['mass'], v['lambda']
    k_phi = v['smc_gain'] / v['smc_boundary']
    return np.array([m, m * lam + k_phi, k_phi * lam]) / m


def pid_polynomial(v):
    p = law.Pid(v)
    # m e''' = -(K_D e'' + K_P e' + K_I e) (the derivative of m e'' = u - m z_ddot_d).
    return np.array([p.mass, p.kd, p.kp, p.ki]) / p.mass


def ardusub_polynomial(v):
    a = ardusub.ArduSubCascade(v)
    # a = z_ddot, a_t = -kv (e' + kp e), (kda s^2 + (1 + kpa) s + kia) a
    # = (kda s^2 + kpa s + kia) a_t (the PID on a_e = a_t - a with u = m (...)).
    lhs = np.polymul([a.kda, 1 + a.kpa, a.kia], [1.0, 0.0, 0.0])
    rhs = np.polymul([a.kda, a.kpa, a.kia], np.polymul([a.kv], [1.0, a.kp]))
    poly = np.trim_zeros(np.polyadd(lhs, rhs), 'f')
    return poly / poly[0]


@pytest.mark.parametrize('name, polynomial, order', [
    ('feedback_linearization', fl_polynomial, 2),
    ('pid', pid_polynomial, 3),
    ('ardusub_equal', ardusub_polynomial, 3),
])
@pytest.mark.parametrize('lam', [1.0, 2.5])
def test_every_law_has_its_poles_at_minus_lambda(scenario, name, polynomial, order, lam):
    # lambda = 1: config/default.yaml as it is; 2.5: the rule re-applied (a sweep).
    v = dict(scenario, **{'lambda': lam})
    if lam != scenario['lambda']:
        v.update(tuning.equal_tuning(v))
    poly = polynomial(v)
    assert_allclose(poly, binomial(lam, order), rtol=1e-12, atol=1e-12 * lam ** order)
    assert_allclose(np.roots(poly), -lam, atol=1e-4 * lam)


def test_default_yaml_holds_the_rule(scenario):
    # config/default.yaml's baselines are equal_tuning's at its m and lambda.
    for name, value in tuning.equal_tuning(scenario).items():
        assert scenario[name] == pytest.approx(value, rel=1e-15), name


@pytest.mark.parametrize('lam', [1.0, 2.5])
def test_the_sliding_modes_layer_has_poles_minus_lambda_and_minus_k_over_m_phi(scenario, lam):
    # Its surface is Eq. 4's lambda; its layer is thinner than the balance condition
    # phi = K/(m lambda), so the layer's own pole -K/(m phi) is faster than -lambda.
    v = dict(scenario, **{'lambda': lam})
    k_over_m_phi = v['smc_gain'] / (v['mass'] * v['smc_boundary'])
    assert k_over_m_phi > lam
    assert_allclose(np.sort(np.roots(sliding_mode_polynomial(v))), [-k_over_m_phi, -lam],
                    rtol=1e-12)


def test_sliding_mode_at_the_balance_condition_is_fl_with_the_nominal_drag_model(scenario):
    # K / phi = m lam (Slotine's balance condition): m (z_ddot_d - lam e') + c z'|z'|
    # - m lam (e' + lam e) is Eq. 4 with d_hat = c z'|z'| (the nominal c), to
    # rounding: why the default layer is thinner than that.
    balance = scenario['smc_gain'] / (scenario['mass'] * scenario['lambda'])
    scenario = dict(scenario, smc_boundary=balance)
    smc, fl = law.SlidingMode(scenario), law.FeedbackLinearization(scenario)
    ref = Reference(0.3, 0.1, -0.02)
    c = scenario['drag_coefficient']
    for z, z_dot in [(0.31, 0.12), (0.25, 0.05), (0.3, 0.1)]:
        sigma = (z_dot - ref.z_dot) + scenario['lambda'] * (z - ref.z)
        assert abs(sigma) < scenario['smc_boundary']
        d_hat = c * z_dot * abs(z_dot)
        assert_allclose(smc.control(z, z_dot, ref, 0.0), fl.control(z, z_dot, ref, d_hat),
                        rtol=1e-12, atol=1e-12)
