"""The controller's modes (core/modes.py): safe output, hold, conventional-FL fallback, ok."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rov_depth_control.core import law, modes, simulation
from rov_depth_control.core.estimator_base import NoEstimator
from rov_depth_control.core.trajectory import Reference

NS = 10**9
T = 10 * NS  # the tick
MS = NS // 1000
TIMEOUTS = modes.Timeouts(state=0.1, reference=0.5, estimate=0.1)
STATE = (T - 10 * MS, (0.5, 0.1))
REF = (T, (0.4, 0.05, 0.01))
EST = (T - 20 * MS, (2.0,))
FULL = Reference(0.4, 0.05, 0.01)
HELD = Reference(0.4, 0.0, 0.0)

# id: (state, ref, estimate, status, reference tracked, d_hat applied)
REAL_TIME = {
    'ok': (STATE, REF, EST, 'ok', FULL, 2.0),
    'no state': (None, REF, EST, 'safe: no state', None, 0.0),
    'state stale': ((T - 101 * MS, (0.5, 0.1)), REF, EST, 'safe: state stale', None, 0.0),
    'state at its timeout': ((T - 100 * MS, (0.5, 0.1)), REF, EST, 'ok', FULL, 2.0),
    'state nan': ((T, (math.nan, 0.1)), REF, EST, 'safe: state non-finite', None, 0.0),
    'state inf': ((T, (0.5, -math.inf)), REF, EST, 'safe: state non-finite', None, 0.0),
    'no reference': (STATE, None, EST, 'safe: no reference', None, 0.0),
    'reference stale': (STATE, (T - 501 * MS, REF[1]), EST, 'hold: reference stale', HELD,
                        2.0),
    'no estimate': (STATE, REF, None, 'fallback: no estimate', FULL, 0.0),
    'estimate stale': (STATE, REF, (T - 101 * MS, (2.0,)), 'fallback: estimate stale', FULL,
                       0.0),
    'estimate nan': (STATE, REF, (T, (math.nan,)), 'fallback: estimate non-finite', FULL, 0.0),
    'estimate inf': (STATE, REF, (T, (math.inf,)), 'fallback: estimate non-finite', FULL, 0.0),
    'stale before non-finite': (STATE, REF, (T - NS, (math.nan,)), 'fallback: estimate stale',
                                FULL, 0.0),
    'hold and fallback': (STATE, (T - NS, REF[1]), None,
                          'hold: reference stale; fallback: no estimate', HELD, 0.0),
    'state first': (None, None, None, 'safe: no state', None, 0.0),
    'then the reference': (STATE, None, None, 'safe: no reference', None, 0.0),
}


@pytest.mark.parametrize('state,ref,estimate,status,reference,d_hat', REAL_TIME.values(),
                         ids=list(REAL_TIME))
def test_decide_in_real_time(state, ref, estimate, status, reference, d_hat):
    mode = modes.decide(T, state, ref, estimate, TIMEOUTS)
    assert mode.status == status
    assert mode.reference == reference
    assert mode.d_hat == d_hat
    assert mode.estimate_used == (d_hat != 0.0)


# Lockstep: the schedule's inputs, however old their stamps; only their values count.
LOCKSTEP = {
    'ok': ((0, (0.5, 0.1)), (T, REF[1]), (-5 * MS, (0.0,)), 'ok', 0.0),
    'old stamps are not stale': ((0, (0.5, 0.1)), (0, REF[1]), (0, (3.0,)), 'ok', 3.0),
    'estimate nan': ((0, (0.5, 0.1)), (0, REF[1]), (0, (math.nan,)),
                     'fallback: estimate non-finite', 0.0),
    'state nan beats a bad estimate': ((0, (0.5, math.nan)), (0, REF[1]), (0, (math.nan,)),
                                       'safe: state non-finite', 0.0),
}


@pytest.mark.parametrize('state,ref,estimate,status,d_hat', LOCKSTEP.values(), ids=list(LOCKSTEP))
def test_decide_in_lockstep_has_no_timeouts(state, ref, estimate, status, d_hat):
    mode = modes.decide(T, state, ref, estimate)
    assert (mode.status, mode.d_hat) == (status, d_hat)


LAW = law.FeedbackLinearization({'mass': 50.0, 'lambda': 2.0})


@pytest.mark.parametrize('state,ref,estimate', [
    (STATE, REF, EST), (STATE, REF, None), (STATE, (T - NS, REF[1]), EST)],
    ids=['ok', 'fallback', 'hold'])
def test_thrust_is_eq4_with_the_modes_reference_and_estimate(state, ref, estimate):
    mode = modes.decide(T, state, ref, estimate, TIMEOUTS)
    u, status = modes.thrust(mode, state[1], LAW)
    assert u == law.control(*state[1], mode.reference, mode.d_hat, LAW.params)
    assert status == mode.status


@pytest.mark.parametrize('state,ref,status,want', [
    (None, REF, 'safe: no state', 'safe: no state'),
    (STATE, None, 'safe: no reference', 'safe: no reference'),
    ((T, (1e308, 1e308)), (T, (-1e308, 0.0, 0.0)), 'ok', 'safe: non-finite command'),
], ids=['safe', 'safe without state values', 'non-finite command'])
def test_thrust_is_zero_in_the_safe_output(state, ref, status, want):
    mode = modes.decide(T, state, ref, EST, TIMEOUTS)
    assert mode.status == status
    assert modes.thrust(mode, state and state[1], LAW) == (0.0, want)


@pytest.mark.parametrize('d_hat,applied', [(1.5, 1.5), (-0.0, -0.0), (0.0, 0.0),
                                           (math.nan, 0.0), (math.inf, 0.0), (-math.inf, 0.0),
                                           (1e308, 1e308)])
def test_a_non_finite_estimate_is_not_applied(d_hat, applied):
    assert modes.estimate_in_use(d_hat) == applied
    batch = modes.estimates_in_use(np.array([d_hat, 3.0]))
    np.testing.assert_array_equal(batch, [applied, 3.0])


class _NanEstimator(NoEstimator):
    """An estimator whose every output is NaN."""

    def step(self, inp):
        return math.nan if self.batch is None else np.full(self.batch, math.nan)


def test_the_simulation_falls_back_to_conventional_fl_like_the_controller(scenario, monkeypatch):
    v = dict(scenario, duration=1.0)
    conventional = simulation.simulate(v, 'none')
    monkeypatch.setattr(simulation, 'make_estimator',
                        lambda kind, values, batch=None: _NanEstimator(values, batch))
    for seeds in (None, [v['seed'], v['seed']]):
        nan = simulation.simulate(v, 'none', seeds=seeds)
        u = nan.u if seeds is None else nan.u[:, 1]
        d_hat = nan.d_hat if seeds is None else nan.d_hat[:, 0]
        np.testing.assert_array_equal(u, conventional.u)  # bit for bit: d_hat = 0 applied
        assert (d_hat == 0.0).all()
