"""The portable exp, and batch == single runs whatever SIMD code numpy dispatches to."""

import json
import math
import os
import subprocess
import sys

import numpy as np
from numpy.testing import assert_allclose
import pytest

from rov_depth_control.core import fpmath


def test_exp_is_accurate_to_about_one_ulp():
    x = np.concatenate([np.linspace(-708.0, 709.0, 20001),
                        np.random.default_rng(3).uniform(-40.0, 0.0, 20000)])
    ours = fpmath.exp_array(x)
    ref = np.array([math.exp(v) for v in x])
    # Degree-13 Taylor after Cody-Waite reduction: truncation < 6e-18 relative,
    # rounding about 1 ulp (2.2e-16), mostly the last two Horner steps'; libm
    # itself is within 1 ulp.
    assert_allclose(ours, ref, rtol=4.5e-16, atol=0.0)


def test_exp_of_floats_equals_exp_of_arrays_bit_for_bit():
    x = np.random.default_rng(4).uniform(-50.0, 5.0, 5000)
    assert np.array_equal(fpmath.exp_array(x), [fpmath.exp(float(v)) for v in x])


@pytest.mark.parametrize('x, expected', [
    (0.0, 1.0), (-0.0, 1.0), (-709.0, 0.0), (-math.inf, 0.0), (710.0, math.inf),
    (math.inf, math.inf)])
def test_exp_edges(x, expected):
    assert fpmath.exp(x) == expected
    assert fpmath.exp_array(np.array([x]))[0] == expected


def test_exp_nan():
    assert math.isnan(fpmath.exp(math.nan))
    assert np.isnan(fpmath.exp_array(np.array([math.nan, 0.0]))).tolist() == [True, False]


_FINGERPRINT = r"""
import hashlib, json
import numpy as np
from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
from rov_depth_control.core import params, simulation
v = dict(params.load_scenario(), duration=2.0)
out = {'enabled': [f for f in __cpu_dispatch__ if __cpu_features__[f]]}
for kind in ('perceptron', 'rbf_gd', 'rbf_pinv'):
    batch = simulation.simulate(v, kind, seeds=[1, 7])
    singles = [simulation.simulate(dict(v, seed=s), kind) for s in (1, 7)]
    out[kind] = {
        'batch_equals_single': all(np.array_equal(batch.u[:, i], s.u) and
                                   np.array_equal(batch.d_hat[:, i], s.d_hat)
                                   for i, s in enumerate(singles)),
        'single': hashlib.sha256(singles[0].u.tobytes() + singles[0].d_hat.tobytes()
                                 ).hexdigest()}
print(json.dumps(out))
"""


def _dispatch_levels():
    """
    Return numpy's dispatched SIMD targets on this CPU.

    The levels are each configuration without the top one, down to none.
    """
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    found = [f for f in __cpu_dispatch__ if __cpu_features__[f]]
    return [found[:i] for i in range(len(found), -1, -1)], found


def test_batch_equals_single_runs_under_every_simd_dispatch():
    # Emulates the CPUs numpy supports with fewer SIMD extensions than this one
    # (NPY_DISABLE_CPU_FEATURES): on each, a batch of seeds equals the single
    # runs, and the single runs do not depend on the dispatch at all.
    levels, found = _dispatch_levels()
    results = []
    for keep in levels:
        env = dict(os.environ)
        disabled = [f for f in found if f not in keep]
        env['NPY_DISABLE_CPU_FEATURES'] = ' '.join(disabled)
        out = subprocess.run([sys.executable, '-c', _FINGERPRINT], env=env, check=True,
                             capture_output=True, text=True, timeout=300).stdout
        res = json.loads(out.strip().splitlines()[-1])
        assert res['enabled'] == keep
        results.append(res)
    for res in results:
        for kind in ('perceptron', 'rbf_gd', 'rbf_pinv'):
            assert res[kind]['batch_equals_single'], (res['enabled'], kind)
            assert res[kind]['single'] == results[0][kind]['single'], (res['enabled'], kind)
