"""The estimator's training sample (core/training.py), shared by the node and the simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rov_depth_control.core import law, training
from rov_depth_control.core.estimator_base import EstimatorInput
from rov_depth_control.core.schedule import period_ns
from rov_depth_control.core.trajectory import Reference

T_P = period_ns(500.0)


@pytest.mark.parametrize('t_j,behind', [(0, False), (T_P - 1, False), (T_P, True),
                                        (7 * T_P, True), (10**18, True)])
def test_only_a_sample_out_of_a_step_has_a_target(t_j, behind):
    assert training.has_step_behind(t_j, T_P) is behind


@pytest.mark.parametrize('z,z_dot,z_ddot,ref,u,mass,lam', [
    (0.5, 0.1, 0.2, Reference(0.4, 0.05, 0.0), 30.0, 50.0, 2.0),
    (-1.25, 0.0, -3.5, Reference(0.0, 0.0, 1.0), -100.0, 80.0, 0.5),
    (0.1, 0.2, 0.3, Reference(0.3, 0.2, 0.1), 0.0, 1.0, 10.0),
])
def test_sample_is_state_sigma_and_f_of_algs_1_3(z, z_dot, z_ddot, ref, u, mass, lam):
    inp = training.sample(z, z_dot, z_ddot, ref, u, mass, lam)
    e, e_dot = z - ref.z, z_dot - ref.z_dot
    # The same operations in the same order as written out: bit for bit.
    assert inp == EstimatorInput(z, z_dot, e_dot + lam * e, u - mass * z_ddot, u)
    assert inp.sigma == law.sliding_variable(*law.tracking_error(z, z_dot, ref), lam)
    assert inp.target == training.target(u, mass, z_ddot)


def test_sample_of_a_batch_is_the_samples_of_its_vehicles():
    z, z_dot, z_ddot = np.array([0.5, -1.0]), np.array([0.1, 0.3]), np.array([0.2, -2.0])
    u = np.array([30.0, -5.0])
    ref = Reference(0.4, 0.05, 0.0)
    batch = training.sample(z, z_dot, z_ddot, ref, u, 50.0, 2.0)
    for i in range(2):
        one = training.sample(float(z[i]), float(z_dot[i]), float(z_ddot[i]), ref, float(u[i]),
                              50.0, 2.0)
        assert tuple(float(x[i]) for x in batch) == tuple(one)


LIMIT = 1e5


@pytest.mark.parametrize('target,rejected', [
    (0.0, False), (LIMIT, False), (-LIMIT, False), (LIMIT * (1 + 1e-15), True),
    (-2 * LIMIT, True), (1e300, True),
    # Not finite: the estimators refuse it themselves, it is no target beyond the limit.
    (math.nan, False), (math.inf, False), (-math.inf, False)])
def test_screen_refuses_a_finite_target_beyond_the_limit(target, rejected):
    inp = EstimatorInput(0.5, 0.1, 0.2, target)
    out, was_rejected = training.screen(inp, LIMIT)
    assert was_rejected is rejected
    assert out[:3] == inp[:3]
    if rejected:
        assert math.isnan(out.target)
    else:
        assert out is inp
