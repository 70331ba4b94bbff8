"""
The seed's own vehicle: a scenario's spread of its physical parameters, drawn per seed.

A scenario may give a parameter P of :data:`VARIED` a spread s (the parameter
``P_spread``): each seed then flies P uniform on [P - s, P + s], a box of
parametric uncertainty as robust control states it (a bound, like the
sliding mode's D, rather than a distribution with tails that reach a negative
mass). The draw comes from the seed's own stream, numpy's generator seeded
with (seed, STREAM), independent of the noise streams of the plant and the
sensors (0, 1, 2, ...): it depends on the seed alone, the same in one run,
in a batch, in any chunk on any worker, and every controller meets the same
vehicle on the same seed. Only the world varies (the plant, its thrusters and
its sensors): the laws and the estimators keep the scenario's nominal model
and nominal latencies (what the designer knows). A drawn delay is rounded to
whole plant periods where it is used (sensors.delay_samples, plant.Plant).
"""

from __future__ import annotations

from typing import Any, Dict, Iterator, Mapping, Optional, Tuple

import numpy as np

# The parameters a scenario may spread: mass (with added mass) and drag of the
# plant, the constant external force (trim), the IMU's bias, the sensors'
# latencies, the command's latency and the thrusters' asymmetry. The order
# fixes the draws: seed s's mass is the same whichever other parameters are
# spread, and names are only ever appended.
VARIED = ('plant_mass_scale', 'plant_drag_scale', 'external_force', 'accelerometer_bias',
          'measurement_delay', 'depth_sensor_delay', 'command_delay',
          'thruster_reverse_ratio')
STREAM = 1000  # far from the noise streams, which count up from 0


def spread_name(name: str) -> str:
    """Return the parameter that holds the spread of ``name``."""
    return f'{name}_spread'


def spreads(values: Mapping[str, Any]) -> Dict[str, float]:
    """Return {name: spread} of every parameter with a spread above 0 in ``values``."""
    out = {}
    for name in VARIED:
        s = float(values.get(spread_name(name), 0.0))
        if s > 0.0:
            out[name] = s
    return out


def extremes(values: Mapping[str, Any]) -> Iterator[Tuple[str, float, float]]:
    """Yield (name, lowest, highest) value a seed may fly, for every spread parameter."""
    for name, s in spreads(values).items():
        if name not in values:
            raise KeyError(name)
        yield name, values[name] - s, values[name] + s


def unit_draws(seeds) -> np.ndarray:
    """
    Return the seeds' draws on [-1, 1), one per name of VARIED.

    Shape (len(VARIED),) for one seed (an int), (len(VARIED), B) for an array of B.
    """
    def one(seed: int) -> np.ndarray:
        return np.random.default_rng((int(seed), STREAM)).uniform(-1.0, 1.0, len(VARIED))

    if np.ndim(seeds) == 0:
        return one(seeds)
    return np.stack([one(s) for s in np.asarray(seeds)], axis=1)


def vehicle(values: Mapping[str, Any], seeds, draws: Optional[np.ndarray] = None
            ) -> Mapping[str, Any]:
    """
    Return ``values`` with every spread parameter drawn for ``seeds``.

    Parameters
    ----------
    values : mapping
        The scenario.
    seeds : int or array of int
        One seed (the drawn values are floats) or a batch (arrays of shape (B,)).
    draws : array, optional
        ``unit_draws(seeds)``, if the caller has them already.

    Returns
    -------
    mapping
        ``values`` itself when nothing is spread, else a new dict.

    """
    s = spreads(values)
    if not s:
        return values
    if draws is None:
        draws = unit_draws(seeds)
    single = np.ndim(seeds) == 0
    out = dict(values)
    for i, name in enumerate(VARIED):
        if name in s:
            x = values[name] + s[name] * draws[i]
            out[name] = float(x) if single else x
    return out
