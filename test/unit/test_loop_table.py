"""
The loop table (compare/loops.py): closed forms of the linear loops, and the simulated loop.

The analysis is continuous-time; the simulated loop runs the laws at
200 Hz on a 500 Hz plant. Its sample-and-hold delays the applied thrust by
the mean age of the sample behind it, 3.4 ms (loops.sampling_delay), and the
laws' discrete integrals and the held feed-forward are each within one
control period (5 ms) of their continuous counterparts. So the simulated
response is the linear one shifted by at most DELTA = 3.4 + 5 ms, which
moves each level crossing by at most DELTA and z by at most DELTA max|z_dot|:
the tolerances of the step checks. A measurement delay adds to the
sampling's, so the simulated delay margin is the linear one minus 3.4 ms.
"""

import math

import numpy as np
import pytest

from rov_depth_control.compare import loops, lti
from rov_depth_control.core import ardusub, simulation
from rov_depth_control.core.params import load_scenario
from rov_depth_control.core.tuning import equal_tuning

T_P = 0.002  # plant period of config/default.yaml [s]
T_C = 0.005  # control period [s]


def scenario(lam=1.0, **overrides):
    """Return the default scenario at lambda with the equal tuning's gains."""
    v = load_scenario()
    v = dict(v, **{'lambda': lam})
    return dict(v, **equal_tuning(v), **overrides)


def linear_plant(values, **overrides):
    """Return values whose plant is m z_ddot = u: no drag, noise, saturation or limits."""
    # The limits of the pilot and of the cascade's integrator are saturations, not the loop.
    out = dict(values, trajectory='steps', setpoint_times=[0.0], setpoint_depths=[0.0],
               noise_std=0.0, drag_coefficient=0.0, initial_depth=0.0, initial_velocity=0.0,
               thrust_limit=1e6, pilot_accel_z=1e3, psc_accz_imax=1e4, duration=20.0)
    out.update(overrides)
    return out


# Closed forms.

@pytest.mark.parametrize('lam', [1.0, 4.0])
def test_feedback_linearization_closed_form(lam):
    # L = (2 lam s + lam^2)/s^2; |L(jw)| = 1: w^4 = 4 lam^2 w^2 + lam^4, so
    # w_c^2 = lam^2 (2 + sqrt 5); arg L = -180 deg + atan(2 w / lam): PM = atan(2 w_c / lam),
    # and the phase stays above -180 deg: no gain margin.
    row = loops.loop_row(scenario(lam), 'none')
    wc = lam * math.sqrt(2.0 + math.sqrt(5.0))
    pm = math.atan(2.0 * wc / lam)
    assert row.controller == row.law == 'feedback_linearization'
    assert row.crossover_rad_s == pytest.approx(wc, rel=1e-9)
    assert row.phase_margin_deg == pytest.approx(math.degrees(pm), rel=1e-9)
    assert math.isinf(row.gain_margin_db) and row.gain_margin_db > 0
    assert row.delay_margin_s == pytest.approx(pm / wc, rel=1e-9)
    # Step: z = 0.1 (1 - (1 + x) e^-x), x = lam t: the 10 % and 90 % levels at x = 0.5318,
    # 3.8897 (solved below); critically damped, no overshoot.
    x10, x90 = (_solve(lambda x, q=q: (1.0 + x) * math.exp(-x) - q, 0.0, 20.0)
                for q in (0.9, 0.1))
    assert row.rise_time_s == pytest.approx((x90 - x10) / lam, rel=1e-7)
    assert row.overshoot_pct == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(loops.closed_loop_poles(scenario(lam), 'none'), [-lam, -lam],
                               rtol=1e-6)


@pytest.mark.parametrize('lam', [1.0, 4.0])
def test_pid_and_ardusub_equal_closed_form(lam):
    # PID at w = lam: L = (3 w s^2 + 3 w^2 s + w^3)/s^3. With x = y w, |L| = 1 gives
    # y^6 - 9 y^4 - 3 y^2 - 1 = 0; arg L = arg(1 - 3 y^2 + 3 j y) - 270 deg. The phase
    # crosses -180 deg at y = 1/sqrt(3), where L = -9: a gain *reduction* margin of
    # -20 log10 9 dB (Routh: s^3 + 3 w k s^2 + 3 w^2 k s + w^3 k is stable for k > 1/9).
    q = max(r.real for r in np.roots([1.0, -9.0, -3.0, -1.0]) if abs(r.imag) < 1e-9)
    y = math.sqrt(q)
    wc = lam * y
    pm = 180.0 + math.degrees(np.angle(1.0 - 3.0 * y * y + 3.0j * y)) - 270.0
    v = scenario(lam)
    pid = loops.loop_row(v, 'pid')
    assert pid.crossover_rad_s == pytest.approx(wc, rel=1e-9)
    assert pid.phase_margin_deg == pytest.approx(pm, rel=1e-9)
    assert pid.gain_margin_db == pytest.approx(-20.0 * math.log10(9.0), rel=1e-9)
    assert pid.delay_margin_s == pytest.approx(math.radians(pm) / wc, rel=1e-9)
    # Step (3 w^2 s + w^3)/(s + w)^3: z/0.1 = 1 - e^-x (1 + x - x^2), x = w t, peak at x = 3:
    # overshoot 5 e^-3.
    assert pid.overshoot_pct == pytest.approx(500.0 * math.exp(-3.0), rel=1e-7)
    x10, x90 = (_solve(lambda x, q=q: 1.0 - math.exp(-x) * (1.0 + x - x * x) - q, 0.0, 3.0)
                for q in (0.1, 0.9))
    assert pid.rise_time_s == pytest.approx((x90 - x10) / lam, rel=1e-7)
    poles = loops.closed_loop_poles(v, 'pid')
    np.testing.assert_allclose(np.poly(poles).real, np.poly([-lam] * 3), rtol=1e-9, atol=1e-9)
    # ArduSub's cascade at equal tuning (kpa = 0): L = kia (s^2 + kv s + kv kp)/s^3, the
    # PID's loop; its setpoint enters through kp only: lam^3/(s + lam)^3, no overshoot.
    cascade = loops.loop_row(v, 'ardusub_equal')
    assert cascade[2:6] == pytest.approx(pid[2:6], rel=1e-9)
    x10, x90 = (_solve(lambda x, q=q: 1.0 - math.exp(-x) * (1.0 + x + x * x / 2.0) - q,
                       0.0, 30.0) for q in (0.1, 0.9))
    assert cascade.rise_time_s == pytest.approx((x90 - x10) / lam, rel=1e-7)
    assert cascade.overshoot_pct == pytest.approx(0.0, abs=1e-9)


def test_sliding_mode_closed_form():
    # Inside the layer: L = (a1 s + a0)/s^2, a1 = lam + K/(m phi), a0 = lam K/(m phi):
    # w_c^2 = (a1^2 + sqrt(a1^4 + 4 a0^2))/2, PM = atan(a1 w_c / a0); poles -lam, -K/(m phi).
    v = scenario(1.0)
    k = v['smc_gain'] / (v['smc_boundary'] * v['mass'])
    a1, a0 = v['lambda'] + k, v['lambda'] * k
    wc = math.sqrt((a1 * a1 + math.sqrt(a1 ** 4 + 4.0 * a0 * a0)) / 2.0)
    row = loops.loop_row(v, 'sliding_mode')
    assert row.crossover_rad_s == pytest.approx(wc, rel=1e-9)
    assert row.phase_margin_deg == pytest.approx(math.degrees(math.atan(a1 * wc / a0)), rel=1e-9)
    assert math.isinf(row.gain_margin_db)
    np.testing.assert_allclose(sorted(loops.closed_loop_poles(v, 'sliding_mode').real),
                               [-k, -v['lambda']], rtol=1e-9)


def test_table_and_markdown():
    v = scenario(1.0)
    rows = loops.loop_table(v, ['none', 'perceptron', 'rbf_pinv', 'disturbance_observer',
                                'pid', 'ardusub'])
    assert [r.controller for r in rows] == ['feedback_linearization', 'pid', 'ardusub']
    assert isinstance(rows[0], loops.LoopRow)
    text = loops.markdown(loops.loop_table(v))
    lines = text.strip().splitlines()
    assert len(lines) == 2 + len(loops.DEFAULT_CONTROLLERS)
    assert lines[0].startswith('| controller | law | crossover [rad/s]')
    assert '| inf |' in lines[2] and '| 647.4 |' in lines[2]  # FL: no gain margin, 647 ms
    # The stock ArduSub's loop: its gains scale with the thrust (T = 2 thrust_limit).
    stock = loops.loop_row(v, 'ardusub')
    weak = loops.loop_row(dict(v, thrust_limit=100.0), 'ardusub')
    assert stock.crossover_rad_s > 100.0 > weak.crossover_rad_s
    with pytest.raises(ValueError):
        loops.loop_row(v, 'lqr')


def test_sampling_delay():
    # Plant steps of one 10 ms cycle: ages at their middles 1, 3, 5, 3, 5 ms.
    assert loops.sampling_delay(scenario()) == pytest.approx(0.0034, abs=1e-12)


# The simulated loop.

def _solve(f, lo, hi):
    """Return the root of f in [lo, hi] by bisection (f changes sign once)."""
    f_lo = f(lo)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if (f(mid) > 0.0) == (f_lo > 0.0):
            lo, f_lo = mid, f(mid)
        else:
            hi = mid
    return 0.5 * (lo + hi)


DELTA = loops.sampling_delay(scenario()) + T_C  # the time shift of the sampled loop [s]


def _check_step(values, controller, sim, size, reference_bandwidth=None):
    """Check a simulated step (z from 0, ``size`` m) against the linear one, shifted <= DELTA."""
    t = sim.plant_t_ns / 1e9
    lin = loops.step_response(values, controller, T_P, len(t), size, reference_bandwidth)
    z_dot_max = float(np.max(np.abs(np.diff(lin)))) / T_P
    bound = DELTA * z_dot_max
    assert np.max(np.abs(sim.z - lin)) <= bound
    rise_s, over_s = lti.rise_and_overshoot(t, sim.z, size)
    rise_l, over_l = lti.rise_and_overshoot(t, lin, size)
    assert rise_s == pytest.approx(rise_l, abs=DELTA)
    assert over_s == pytest.approx(over_l, abs=100.0 * bound / size)
    return rise_s, over_s


@pytest.mark.parametrize('lam', [1.0, 4.0])
@pytest.mark.parametrize('controller', ['none', 'pid', 'ardusub_equal', 'sliding_mode'])
def test_setpoint_step_matches_simulation(controller, lam):
    # The table's step: z_d jumps, no feed-forward. On m z_ddot = u it is an initial error
    # of -size with the reference at rest: start at -size, hold z_d = 0, shift by +size.
    # Sliding mode is linear only inside its layer |e_dot + lam e| < phi: lam size < phi.
    size = loops.STEP if controller != 'sliding_mode' else 0.2 * scenario()['smc_boundary'] / lam
    v = linear_plant(scenario(lam), initial_depth=-size, duration=12.0 / lam)
    sim = simulation.simulate(v, controller)
    sim.z = sim.z + size
    rise, over = _check_step(v, controller, sim, size)
    if controller != 'sliding_mode':
        row = loops.loop_row(v, controller)
        assert rise == pytest.approx(row.rise_time_s, abs=DELTA)
        assert over == pytest.approx(row.overshoot_pct, abs=0.5)


@pytest.mark.parametrize('controller', ['none', 'pid', 'ardusub_equal'])
def test_shaped_step_with_feed_forward_matches_simulation(controller):
    # A steps trajectory: the reference model at w = lam shapes the 0.1 m step and its
    # derivatives are fed forward; FL and the PID then follow z_d exactly (the linear
    # model's F = m s^2 + C), the cascade's integrator-only acceleration loop does not.
    v = linear_plant(scenario(1.0), setpoint_depths=[loops.STEP], reference_bandwidth=1.0,
                     duration=15.0)
    _check_step(v, controller, simulation.simulate(v, controller), loops.STEP, 1.0)


def _growth(values, controller, periods, delay_samples):
    """Return the simulated oscillation's growth rate [1/s] at a measurement delay."""
    wc = loops.loop_row(values, controller).crossover_rad_s
    period = 2.0 * math.pi / wc
    v = dict(values, measurement_delay=delay_samples * T_P, duration=periods * period)
    z = simulation.simulate(v, controller).z
    if not np.all(np.isfinite(z)):
        return math.inf
    # Peak |z| per period over the second half: log-linear in time for one dominant
    # oscillation (the delayed loop's other modes have died out by then).
    per = int(round(period / T_P))
    peaks = [np.max(np.abs(z[i:i + per])) for i in range(len(z) // 2, len(z) - per + 1, per)]
    return float(np.polyfit(np.arange(len(peaks)) * per * T_P, np.log(peaks), 1)[0])


@pytest.mark.parametrize('controller', ['none', 'pid', 'ardusub_equal'])
def test_delay_margin_matches_simulation(controller):
    # Bisection on whole plant periods D of measurement delay for the first D whose step
    # response stops converging (peak |z| per period no longer decreasing). The sampled
    # loop's margin is in ((D - 1) T_p, D T_p]; the linear margin minus the sample-and-
    # hold's 3.4 ms must fall there, within EPS for what the mean age leaves out: the
    # hold's gain sinc(w T/2) and the discrete integral's half-period lead, both far below
    # 0.5 ms at crossovers of 2-3 rad/s.
    eps = 0.5e-3
    v = linear_plant(scenario(1.0), initial_depth=-0.01)
    row = loops.loop_row(v, controller)
    periods = 12

    def diverges(d):
        return _growth(v, controller, periods, d) >= 0.0

    lo, hi = 0, int(math.ceil(1.5 * row.delay_margin_s / T_P))
    assert not diverges(lo) and diverges(hi)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if diverges(mid):
            hi = mid
        else:
            lo = mid
    predicted = row.delay_margin_s - loops.sampling_delay(v)
    assert (hi - 1) * T_P - eps < predicted <= hi * T_P + eps


def test_navigation_filter_is_transparent():
    # (s^3 + k1 s^2 + k2 s + k3) z^ = s a_m + (k1 s^2 + k2 s + k3) z_m: with a_m = z_m'' the
    # estimate is z_m itself; fed a consistent smooth motion, the sampled filter follows it
    # to its Euler steps' O(dt) error, while an IMU that reads 0 leaves it far behind.
    v = scenario()
    dt = T_C
    t = np.arange(2000) * dt
    z, z_dot, z_ddot = np.sin(t), np.cos(t), -np.sin(t)
    for a_m, bound in ((z_ddot, 0.01), (0.0 * z_ddot, None)):
        law = ardusub.ArduSub(v)
        z_hat = np.array([law.navigation(z[k], z_dot[k], a_m[k])[0] for k in range(len(t))])
        err = np.max(np.abs(z_hat - z))
        if bound is None:
            assert err > 0.3
        else:
            assert err < bound


def test_navigation_filter_in_the_closed_loop(monkeypatch):
    # The stock ArduSub with its navigation filter against the same law on the raw
    # sensors: the 0.1 m step differs by under 2 % of the step (the filter's Euler steps
    # at 200 Hz inside a 216 rad/s acceleration loop), far below the loop's own response.
    v = linear_plant(scenario(), initial_depth=-loops.STEP, thrust_limit=1000.0, duration=5.0)
    with_filter = simulation.simulate(v, 'ardusub')
    monkeypatch.setattr(ardusub.ArduSub, 'navigation', ardusub.ArduSubCascade.navigation)
    raw = simulation.simulate(v, 'ardusub')
    assert np.max(np.abs(with_filter.z - raw.z)) < 0.02 * loops.STEP
