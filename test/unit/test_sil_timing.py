"""Scenarios whose events real-time timing cannot reproduce are named before the run."""

import pytest

from rov_depth_control import deadlines
from rov_depth_control.core.params import load_scenario
from rov_depth_control.sil.checks import timing_warnings, WAVE_PHASE_TOLERANCE

BUDGET = deadlines.BUDGET_S
# The shortest wave period the budget shifts by at most the tolerance: 2 pi budget / tol.
SHORTEST_WAVE = 2 * 3.141592653589793 * BUDGET / WAVE_PHASE_TOLERANCE


@pytest.mark.parametrize('changes, named', [
    ({}, []),
    ({'payload_force': 9.81, 'payload_pickup_time': 10.0, 'payload_drop_time': 25.0}, []),
    ({'payload_force': 9.81, 'payload_pickup_time': BUDGET / 2, 'payload_drop_time': 25.0},
     ['payload_pickup_time']),
    ({'payload_force': 0.0, 'payload_pickup_time': BUDGET / 2, 'payload_drop_time': 25.0}, []),
    ({'trajectory': 'steps', 'setpoint_times': [0.0, BUDGET / 4], 'setpoint_depths': [1.0, 2.0]},
     ['setpoint_times']),
    ({'trajectory': 'steps', 'setpoint_times': [0.0, 15.0], 'setpoint_depths': [1.0, 2.0]}, []),
    ({'wave_force_amplitude': 10.0, 'wave_period': 8.0}, []),
    ({'wave_force_amplitude': 10.0, 'wave_period': SHORTEST_WAVE * 1.01}, []),
    ({'wave_force_amplitude': 10.0, 'wave_period': SHORTEST_WAVE * 0.99}, ['wave_period']),
    ({'wave_force_amplitude': 0.0, 'wave_period': 0.5}, []),
])
def test_events_within_the_real_time_budget_are_named(changes, named):
    lines = timing_warnings(dict(load_scenario(), **changes))
    assert len(lines) == len(named)
    for line, name in zip(lines, named):
        assert name in line and '\n' not in line and '--lockstep' in line
