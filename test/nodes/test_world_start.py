"""The plant holds the vehicle until the reference's t = 0, then starts its world there."""

from __future__ import annotations

from decimal import Decimal
import re

from node_harness import graph
import numpy as np

from rov_depth_control import topics
from rov_depth_control.core.plant import Plant, PlantParams
from rov_depth_control.core.schedule import NS, period_ns
from rov_depth_control.core.sensors import DepthSensor
from rov_depth_control.nodes.plant import PlantNode
from rov_depth_control.nodes.trajectory import TrajectoryNode
from rov_depth_control.ros.node_parameters import scenario_defaults
from rov_depth_control.ros.qos import STREAM_QOS

# Low rates keep one Python executor ahead of the wall clock on a loaded machine;
# a 2 s wave makes any offset between the world's clock and t = 0 show in d.
WORLD = {'plant_rate': 50.0, 'control_rate': 25.0, 'wave_force_amplitude': 10.0,
         'wave_period': 2.0}


def _world_samples(n: int):
    """(z, z_dot, d) of samples 0 .. n-1 of the world with no thrust: core.plant alone."""
    v = dict(scenario_defaults(), **WORLD)
    plant = Plant(PlantParams.from_values(v), v['initial_depth'], v['initial_velocity'],
                  period_ns(v['plant_rate']) / NS, v['seed'])
    sensor = DepthSensor(v, v['seed'])
    rows = []
    for _ in range(n):
        z, z_dot, _ = sensor.read(plant.steps, plant.z, plant.z_dot, plant.z_ddot)
        rows.append((z, z_dot, plant.disturbance))
        plant.step(0.0)
    return np.array(rows)


def test_the_plant_holds_until_the_reference_starts_and_its_world_starts_at_that_t0():
    sample_topics = (topics.DEPTH, topics.VELOCITY, topics.DISTURBANCE)
    with graph() as g:
        probe = g.probe(STREAM_QOS, sample_topics + (topics.REF_DEPTH,))
        probe.listen_status(topics.PLANT_STATUS)
        plant = g.add(PlantNode, **WORLD)
        assert g.spin_until(lambda: probe.count(topics.DEPTH) >= 10, 5.0)
        g.spin_for(0.2)
        assert [s for _, s in probe.status] == [topics.PLANT_STATUS_HOLDING]
        held = probe.count(topics.DEPTH)
        v = plant.params.values
        # Held as on a crane: the initial state exactly, whatever the waves do.
        assert (probe.series(topics.DEPTH)[1] == v['initial_depth']).all()
        assert (probe.series(topics.VELOCITY)[1] == v['initial_velocity']).all()

        g.add(TrajectoryNode, control_rate=WORLD['control_rate'])
        assert g.spin_until(lambda: probe.status[-1][1].startswith('running'), 5.0)
        assert g.spin_until(lambda: probe.count(topics.DEPTH) >= held + 40, 5.0)

    status = probe.status[-1][1]
    t0_ns = int(Decimal(re.search(r't = 0 at stamp ([0-9.]+) s', status).group(1)) * NS)
    assert t0_ns == probe.series(topics.REF_DEPTH)[0][0]  # the reference's t = 0
    assert float(re.search(r'held ([0-9.]+) s', status).group(1)) >= 0.2

    stamps, z = probe.series(topics.DEPTH)
    assert (np.diff(stamps) > 0).all()  # one stream: its stamps never go back
    t_p = period_ns(WORLD['plant_rate'])
    world = (stamps >= t0_ns) & ((stamps - t0_ns) % t_p == 0)
    j = (stamps[world] - t0_ns) // t_p
    # Every sample is held (the initial state, before the world's first one) or of the world.
    first = np.argmax(world)
    assert world[first:].all() and (z[:first] == v['initial_depth']).all()
    # The world's sample j is core.plant's sample j: F_ext(t) and the noise start at t0.
    expected = _world_samples(int(j[-1]) + 1)
    for col, topic in enumerate(sample_topics):
        by_stamp = dict(zip(*probe.series(topic)))
        got = [(k, by_stamp[t]) for k, t in zip(j, stamps[world]) if t in by_stamp]
        assert len(got) >= 30  # 40 samples were waited for; the last may lack a topic
        np.testing.assert_array_equal([x for _, x in got], expected[[k for k, _ in got], col])
