"""
Heave dynamics of the ROV, Eq. 2: m z_ddot = -c z_dot |z_dot| + u + F_ext(t).

Notation (Fossen-style, NED so depth z is positive down):
z [m] depth, z_dot [m/s] heave velocity, u [N] thrust, F_ext [N] the
unmodelled external force of the scenario (buoyancy, a payload, waves). The
functions are written with arithmetic operators only, so ``z`` and ``z_dot``
may be floats (one run) or numpy arrays (a batch of runs, one per element)
without a second implementation; F_ext(t) is one float per instant, computed
with Python's math for every element alike.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Iterator, Mapping, Tuple

import numpy as np

from . import elementwise, fpmath


@dataclass(frozen=True)
class PlantParams:
    """
    Physical constants of the plant: Eq. 2, its external force, its thrusters.

    Attributes
    ----------
    mass : float
        The plant's true m [kg] (the nominal one times ``plant_mass_scale``).
    drag_coefficient : float
        The plant's true c [kg/m].
    external_force : float
        Constant force, positive down [N] (net buoyancy); part of the disturbance d.
    noise_std : float
        Std of the white acceleration noise [m/s^2], held over one step.
    thrust_limit : float
        Thruster saturation [N]; saturation lives in the plant.
    payload_force, payload_pickup_time, payload_drop_time : float
        A payload's force [N] while pickup <= t < drop [s].
    wave_force_amplitude, wave_period : float
        A sinusoidal force A sin(2 pi t / T) [N], [s].
    thruster_time_constant : float
        First-order thruster lag tau [s]; 0: the thrust is the command.
    thruster_deadband : float
        Dead zone d [N] of the thrusters around zero command; 0: none.
    thruster_rate_limit : float
        Largest rate of change of the thrust [N/s]; 0: none.
    thruster_curve : float
        q in [0, 1]: past the dead zone the thrust is L x ((1 - q) x + q x^2)
        of the command's fraction x of the limit L (a propeller's thrust
        grows about quadratically with its speed near neutral); 0: linear.
    thruster_reverse_ratio : float or array
        Thrust upwards (negative) over thrust downwards for the same command:
        a propeller in reverse is weaker; 1: symmetric. Per seed where spread.
    command_delay : float or array
        Latency from the controller's command to the thrusters [s] (a topside
        loop's link); 0: none. Per seed where spread.

    """

    mass: float
    drag_coefficient: float
    external_force: float = 0.0
    noise_std: float = 0.0
    thrust_limit: float = float('inf')
    payload_force: float = 0.0
    payload_pickup_time: float = 0.0
    payload_drop_time: float = 0.0
    wave_force_amplitude: float = 0.0
    wave_period: float = 1.0
    thruster_time_constant: float = 0.0
    thruster_deadband: float = 0.0
    thruster_rate_limit: float = 0.0
    thruster_curve: float = 0.0
    thruster_reverse_ratio: Any = 1.0
    command_delay: Any = 0.0

    @classmethod
    def from_values(cls, v: Mapping[str, Any]) -> 'PlantParams':
        """Return the plant of a scenario: the nominal model scaled to the true vehicle."""
        return cls(v['mass'] * v['plant_mass_scale'],
                   v['drag_coefficient'] * v['plant_drag_scale'], v['external_force'],
                   v['noise_std'], v['thrust_limit'], v['payload_force'],
                   v['payload_pickup_time'], v['payload_drop_time'], v['wave_force_amplitude'],
                   v['wave_period'], v['thruster_time_constant'], v['thruster_deadband'],
                   v['thruster_rate_limit'], v['thruster_curve'], v['thruster_reverse_ratio'],
                   v['command_delay'])


def external_force(t: float, params: PlantParams) -> float:
    """Return F_ext(t) [N] at time ``t`` [s]: constant + payload step + sinusoid."""
    return force_sum(params.external_force, payload_force(t, params), wave_force(t, params))


def payload_force(t: float, params: PlantParams) -> float:
    """Return the payload's part of F_ext at time ``t`` [N]: its force while carried, else 0."""
    if params.payload_force and params.payload_pickup_time <= t < params.payload_drop_time:
        return float(params.payload_force)
    return 0.0


def wave_force(t: float, params: PlantParams) -> float:
    """Return the waves' part of F_ext at time ``t`` [N]: a sinusoid (0 without waves)."""
    if params.wave_force_amplitude:
        return params.wave_force_amplitude * math.sin(2.0 * math.pi * t / params.wave_period)
    return 0.0


def force_sum(constant, payload: float, wave: float):
    """
    Return F_ext [N]: the constant force (a float, or an array of seeds') plus the timed parts.

    A part that is 0 is not added (the sum's bits are those of the parts
    present). Arithmetic and comparisons only: the compiled engine compiles it.
    """
    f = constant
    # f = f + ..., not f += ...: a spread force is the params' own array, never to be changed.
    if payload != 0.0:
        f = f + payload
    if wave != 0.0:
        f = f + wave
    return f


def constant_external_force(params: PlantParams):
    """Return F_ext [N] where it is the same at every t (no payload, no waves), else None."""
    if params.payload_force or params.wave_force_amplitude:
        return None
    return external_force(0.0, params)


def disturbance(z_dot, params: PlantParams, t: float = 0.0):
    """
    Return the unmodelled force d of Eq. 3 (z_ddot = (u - d)/m) at time ``t`` [N].

    d = c z_dot|z_dot| - F_ext(t).
    """
    return params.drag_coefficient * z_dot * abs(z_dot) - external_force(t, params)


def acceleration(z_dot, u, params: PlantParams, w=0.0, t: float = 0.0):
    """z_ddot of Eq. 2 at time ``t`` with the noise sample ``w`` [m/s^2] added."""
    return (u - disturbance(z_dot, params, t)) / params.mass + w


def update(t: float, x: Tuple[Any, Any], u, params: PlantParams, dt: float, w=0.0):
    """
    One RK4 step of Eq. 2 from ``t`` over ``dt`` [s] with u, F_ext(t) and noise ``w`` held.

    Pure function ``f(t, x, u, params)``. Holding F_ext over one plant period
    (2 ms) is a zero-order hold far faster than any force of the scenarios.

    Returns
    -------
    (z, z_dot, z_ddot) at ``t + dt``; z_ddot is the measured (noisy) acceleration
    at the end of the step, with the force of the step.

    """
    b = (u + external_force(t, params)) / params.mass + w
    return rk4(x[0], x[1], b, params.drag_coefficient / params.mass, dt)


def rk4(z, v, b, c_m, dt: float):
    """
    One RK4 step of z_ddot = b - c_m v|v| over ``dt`` [s]: (z, z_dot, z_ddot) at its end.

    Eq. 2 divided by m, with b = (u + F_ext)/m + w held over the step and
    c_m = c/m. Arithmetic operators only: floats, arrays, and the compiled
    engine (compare/compiled.py) compiles this very function.
    """
    k1 = b - c_m * v * abs(v)
    v2 = v + 0.5 * dt * k1
    k2 = b - c_m * v2 * abs(v2)
    v3 = v + 0.5 * dt * k2
    k3 = b - c_m * v3 * abs(v3)
    v4 = v + dt * k3
    k4 = b - c_m * v4 * abs(v4)
    z_new = z + dt / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
    v_new = v + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return z_new, v_new, b - c_m * v_new * abs(v_new)


def dead_zone(u, deadband: float):
    """
    Return the thrust of command ``u`` through the thrusters' dead zone d [N].

    sign(u) max(|u| - d, 0): the controller maps thrust to the ESC's PWM
    linearly through neutral, and the ESC gives no thrust within its deadband
    around neutral, so the first d newtons of every command are lost. Floats
    or arrays; the compiled engine compiles the floats' branch.
    """
    if isinstance(u, float):
        x = abs(u) - deadband
        if x < 0.0:  # NaN stays NaN, as in the arrays
            x = 0.0
        return -x if u < 0.0 else x
    x = np.maximum(np.abs(u) - deadband, 0.0)
    return np.where(u < 0.0, -x, x)


def saturate(u, limit, ops=None):
    """
    Clamp the commanded thrust to the actuator limit [N].

    Floats without ``ops`` (the compiled engine compiles that branch: numba
    prunes an omitted argument's ``is None``); arrays, or INDI's vector values
    in the compiled engine, through ``ops`` (:mod:`.elementwise`'s).
    """
    if ops is None:
        return -limit if u < -limit else (limit if u > limit else u)
    return ops.clip(u, -limit, limit)


def thrust_curve(u, curve: float, reverse_ratio, limit: float):
    """
    Return the thrust of the saturated command ``u`` through the thrusters' curve [N].

    u ((1 - q) + q |u| / L), then times the reverse ratio r where negative
    (PlantParams.thruster_curve q, thruster_reverse_ratio r, thrust_limit L).
    A float for one vehicle (its ratio a float), arrays for a batch (the
    ratio per seed or one); the compiled engine compiles the floats' branch.
    """
    q, r = curve, reverse_ratio
    # x, not u again: numba's isinstance needs u assigned once.
    if isinstance(u, float):
        x = u * ((1.0 - q) + q * abs(u) / limit) if q else u
        return x * r if x < 0.0 else x
    x = u * ((1.0 - q) + q * np.abs(u) / limit) if q else u
    return np.where(x < 0.0, x * r, x) if np.any(np.asarray(r) != 1.0) else x


def command_delay_steps(params: PlantParams, dt: float):
    """Return the command's latency in steps of ``dt`` [s]: an int array (one or per seed)."""
    return np.rint(np.asarray(params.command_delay, dtype=float) / dt).astype(np.int64)


def thruster_gain(params: PlantParams, dt: float) -> float:
    """
    Return a = 1 - e^(-dt/tau) of the thrusters' first-order lag per step (1: no lag).

    The lag's exact discretization for a command held over the step:
    u_applied <- u_applied + a (u_saturated - u_applied).
    """
    tau = params.thruster_time_constant
    return 1.0 if tau <= 0.0 else 1.0 - fpmath.exp(-dt / tau)


def thruster_response(thrust, u, gain, max_step, ops=None):
    """
    Return the thrust after one step from ``thrust`` towards the saturated command ``u`` [N].

    The lag's step ``gain`` (u - thrust) (:func:`thruster_gain`), no larger
    than ``max_step`` = rate limit x dt in magnitude (0: no limit): a
    propeller spools up no faster than its motor can accelerate it. Floats
    without ``ops`` (compiled by the compiled engine, as :func:`saturate`),
    or arrays and vector values through ``ops``, whose ``gain`` and
    ``max_step`` may be per-vehicle values: no branch on them there.
    """
    if ops is None:
        step = u - thrust if gain == 1.0 else gain * (u - thrust)
        if max_step and abs(step) > max_step:
            return thrust + (max_step if step > 0.0 else -max_step)
        return u if gain == 1.0 else thrust + step
    step = gain * (u - thrust)  # 1.0 x: the same bits as u - thrust
    free = ops.where(gain == 1.0, u, thrust + step)
    limited = thrust + ops.clip(step, -max_step, max_step)
    return ops.where((max_step != 0.0) & (abs(step) > max_step), limited, free)


def noise_generator(seed, stream: int = 0):
    """
    Return the generator of one noise stream of one seed (numpy's, seeded by both).

    Stream 0 is the plant's (seeded by the seed alone); another stream, a
    sensor's, is independent of it.
    """
    return np.random.default_rng(int(seed) if stream == 0 else (int(seed), stream))


class NoiseSource:
    """
    Deterministic white noise: one N(0, std^2) sample per call (a plant step, a reading).

    Each seed has its own generator; a batch of seeds draws the same sequence
    per seed as a single run with that seed, so batched runs equal single ones.
    """

    # Samples drawn per generator at a time, at most: a batch draws fewer, so that
    # its buffer stays in the CPU's cache (a pure speed choice: a generator's
    # sequence is the same whatever the sizes it is drawn in).
    CHUNK = 4096
    BATCH_BUFFER = 1 << 18

    def __init__(self, seeds, std: float, stream: int = 0):
        import numpy as np
        self._np = np
        self._scalar = np.ndim(seeds) == 0
        self._gens = [noise_generator(s, stream) for s in np.atleast_1d(seeds)]
        self._chunk = max(64, min(self.CHUNK, self.BATCH_BUFFER // len(self._gens)))
        self._std = float(std)
        self._buf = None
        self._pos = self._chunk

    def next(self):  # noqa: A003 (public API: simulation.py and test_plant.py call .next())
        """Return the next noise sample: a float for one seed, an array for a batch."""
        if self._pos == self._chunk:
            self._draw()
        sample = self._buf[self._pos]
        self._pos += 1
        return sample

    def samples(self) -> Iterator[Any]:
        """
        Yield the samples :meth:`next` would return from here on, at less cost per sample.

        One source serves one of the two: a sample this took is not :meth:`next`'s.
        """
        while True:
            if self._pos == self._chunk:
                self._draw()
            rest, self._pos = self._buf[self._pos:], self._chunk
            yield from rest

    def _draw(self) -> None:
        # One row per seed, filled in place (a stacked copy would cost more than
        # drawing the samples); a step's samples are then column ``pos``.
        buf = self._np.empty((len(self._gens), self._chunk))
        for g, row in zip(self._gens, buf):
            g.standard_normal(out=row)
        buf *= self._std
        # One vehicle: plain floats, cheaper to hand out one at a time.
        self._buf = buf[0].tolist() if self._scalar else buf.T
        self._pos = 0


class Plant:
    """
    Stateful plant: Eq. 2 integrated by RK4 at a fixed step, behind the thrusters.

    One vehicle on floats (``seed`` an int) or a batch on arrays (``seed`` an
    array of seeds, one vehicle each).

    Parameters
    ----------
    params : PlantParams
    z0, z_dot0 : float
        Initial depth [m] and velocity [m/s].
    dt : float
        Integration step [s] (1/plant_rate).
    seed : int or array of int
        Seed(s) of the noise generator.

    """

    def __init__(self, params: PlantParams, z0: float, z_dot0: float, dt: float, seed):
        import numpy as np
        self.params = params
        self.dt = dt
        single = np.ndim(seed) == 0
        shape = () if single else (len(seed),)
        self.z = float(z0) if single else np.full(shape, float(z0))
        self.z_dot = float(z_dot0) if single else np.full(shape, float(z_dot0))
        self.z_ddot = acceleration(self.z_dot, 0.0, params)
        self.thrust = 0.0 if single else np.zeros(shape)  # what the thrusters deliver [N]
        self._noise = NoiseSource(seed, params.noise_std)
        self._single = single
        self._noise_samples = self._noise.samples()
        # What step() takes from the params (_derive), once per params, not per step
        self._derived = (None,)
        self.steps = 0
        self.saturated_steps = 0
        # The command's latency, fixed for the run (the plant node's is read-only).
        delay = command_delay_steps(params, dt)
        self._commands = _CommandLine(delay, shape) if np.any(delay) else None

    @property
    def t(self) -> float:
        """Time of the current state [s]."""
        return self.steps * self.dt

    @property
    def disturbance(self):
        """Return the true unmodelled force d at the current state [N]."""
        d = disturbance(self.z_dot, self.params, self.t)
        return float(d) if self._single else d

    def step(self, u_cmd):
        """
        Advance one step with commanded thrust ``u_cmd``; return the thrust applied over it.

        The command reaches the thrusters ``command_delay`` later (the one
        of that many steps before, 0 until then). The thrusters: dead zone,
        saturation, their curve (:func:`thrust_curve`), then the lag (the
        exact step response of a first-order lag) with the rate limit; each
        skipped where its parameter is 0. Then :func:`update`'s RK4 step.
        """
        p = self.params
        derived = self._derived
        if derived[0] is not p:  # params may be replaced while running (the node's updates)
            derived = self._derived = self._derive(p)
        _, lagged, a, max_step, c_m, force, curved = derived
        if self._commands is not None:
            u_cmd = self._commands.push(u_cmd)
        if self._single:
            u = float(u_cmd)
            if p.thruster_deadband:
                u = dead_zone(u, p.thruster_deadband)
            lim = p.thrust_limit
            u_sat = -lim if u < -lim else (lim if u > lim else u)  # saturate() of a float
            if u_sat != u:  # a NaN command counts too (NaN != NaN)
                self.saturated_steps += 1
        else:
            u = u_cmd
            if p.thruster_deadband:
                u = dead_zone(u, p.thruster_deadband)
            u_sat = saturate(u, p.thrust_limit, elementwise.ArrayOps)
        u = u_sat
        if curved:
            u = thrust_curve(u, p.thruster_curve, p.thruster_reverse_ratio, p.thrust_limit)
        if lagged:
            u = thruster_response(self.thrust, u, a, max_step,
                                  None if self._single else elementwise.ArrayOps)
        self.thrust = u
        if force is None:
            force = external_force(self.steps * self.dt, p)
        # update() with its quotient c/m and a constant F_ext taken once per params
        b = (u + force) / p.mass + next(self._noise_samples)
        self.z, self.z_dot, self.z_ddot = rk4(self.z, self.z_dot, b, c_m, self.dt)
        self.steps += 1
        return u

    def _derive(self, p: PlantParams):
        """
        Return what :meth:`step` takes from params ``p``, as a tuple.

        (p, whether the thrusters lag or are rate limited, their gain and max
        step per step, c/m, :func:`constant_external_force`, whether the
        thrust curve is other than the identity).
        """
        a, max_step = thruster_gain(p, self.dt), p.thruster_rate_limit * self.dt
        curved = bool(p.thruster_curve) or bool(np.any(np.asarray(p.thruster_reverse_ratio)
                                                       != 1.0))
        return (p, a != 1.0 or bool(max_step), a, max_step, p.drag_coefficient / p.mass,
                constant_external_force(p), curved)


class _CommandLine:
    """The commands on their way to the thrusters: each comes out ``delay`` steps later."""

    def __init__(self, delay, shape):
        self.delay = delay  # an int, or an int array per seed
        self.length = int(np.max(delay)) + 1
        self.per_seed = np.ndim(delay) > 0
        self._ring = np.zeros((self.length,) + shape)
        self._seeds = np.arange(shape[0]) if shape else None
        self._j = 0

    def push(self, u_cmd):
        """Take this step's command; return the one that reaches the thrusters now."""
        n, j = self.length, self._j
        self._ring[j % n] = u_cmd
        self._j = j + 1
        # Before the first command of `delay` steps ago: nothing (the ring's zeros).
        if self.per_seed:
            return self._ring[(j - self.delay) % n, self._seeds]
        out = self._ring[(j - self.delay) % n]
        return float(out) if out.ndim == 0 else out.copy()
