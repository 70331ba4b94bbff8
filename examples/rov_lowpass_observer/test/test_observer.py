"""The example estimator on its own: order 1 is the built-in observer; a constant is matched."""

import numpy as np
import pytest
from rov_depth_control.core.estimator_base import EstimatorInput
from rov_depth_control.core.estimators import make_estimator
from rov_depth_control.core.params import load_scenario
from rov_lowpass_observer import LowPassObserver


def _values(**own):
    values = dict(load_scenario(), lowpass_cutoff=20.0, lowpass_order=2)
    values.update(own)
    return values


def _inputs(n, batch=None, seed=3):
    rng = np.random.default_rng(seed)
    shape = (n,) if batch is None else (n, batch)
    z, z_dot, sigma, f = (rng.normal(size=shape) for _ in range(4))
    f[n // 2] = np.nan  # a rejected sample in the middle
    return [EstimatorInput(*(x[i] if batch else float(x[i]) for x in (z, z_dot, sigma, f)))
            for i in range(n)]


@pytest.mark.parametrize('batch', [None, 3])
def test_order_one_is_the_built_in_disturbance_observer_bit_for_bit(batch):
    values = _values(lowpass_order=1, observer_cutoff=7.0, lowpass_cutoff=7.0)
    ours = LowPassObserver(values, batch)
    theirs = make_estimator('disturbance_observer', values, batch)
    for inp in _inputs(200, batch):
        np.testing.assert_array_equal(ours.step(inp), theirs.step(inp))


def test_a_batch_is_its_single_runs():
    values = _values(lowpass_order=3)
    batch, singles = LowPassObserver(values, 3), [LowPassObserver(values) for _ in range(3)]
    for inp in _inputs(100, 3):
        got = batch.step(inp)
        want = [s.step(EstimatorInput(*(float(x[i]) for x in inp[:4])))
                for i, s in enumerate(singles)]
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize('order', [1, 2, 4])
def test_a_constant_disturbance_is_matched(order):
    # Each stage passes a constant with gain 1. At 20 Hz and 200 Hz a = 0.47: after
    # 200 ticks what is left of the step is below (1 - a)^200 times a polynomial of
    # degree order - 1 in the tick count, about 1e-50 of it: the estimate is f to rounding.
    est = LowPassObserver(_values(lowpass_order=order))
    for _ in range(200):
        d_hat = est.step(EstimatorInput(0.0, 0.0, 0.0, 12.5))
    assert d_hat == pytest.approx(12.5, rel=1e-12)


def test_a_higher_order_lags_more():
    # After one tick the first stage has moved by a f, the n-th by a^n f.
    one, two = (LowPassObserver(_values(lowpass_order=n)) for n in (1, 2))
    inp = EstimatorInput(0.0, 0.0, 0.0, 10.0)
    assert one.step(inp) == pytest.approx(10.0 * one.gain)
    assert two.step(inp) == pytest.approx(10.0 * two.gain ** 2)
