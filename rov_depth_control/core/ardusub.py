"""
ArduSub's depth hold: ArduPilot's AC_PosControl z axis as laws of this package.

Two laws share the cascade below: ``ardusub`` flies it as a BlueROV2 flies
it (:class:`ArduSub`: ArduSub's default gains and filters, its throttle
scaled to the vehicle, its velocity and acceleration from a navigation
filter that estimates and removes the accelerometer's bias, as ArduPilot's
EKF does before AC_PosControl sees the acceleration), ``ardusub_equal`` is
the cascade at the package's equal tuning on the raw IMU acceleration
(:class:`ArduSubCascade`).

The cascade (libraries/AC_AttitudeControl/AC_PosControl.cpp, z axis; z and
velocities positive down here):

* position P: z_dot_t = z_dot_d + Kp (z_d - z), limited to the pilot's
  climb and descent rates, -PILOT_SPEED_UP <= z_dot_t <= PILOT_SPEED_DN;
* velocity P: z_ddot_t = z_ddot_d + Kv (z_dot_t - z_dot), limited to
  |z_ddot_t| <= PILOT_ACCEL_Z; the feed-forward z_ddot_d is dropped while
  z_dot_t is held at a limit (it is the demand's derivative, which is then 0);
* acceleration PID on the measured (IMU) acceleration, a_e = z_ddot_t - z_ddot:
  P a_e + I integral(a_e) + D a_e', the integral limited to |I| <= IMAX and
  frozen while the thrusters saturate in its direction;
* thrust u = m (P a_e + I + D a_e'): the throttle, scaled to the vehicle.

Units and scaling to the vehicle. ArduPilot's gains are in cm and in
throttle: throttle = 0.001 PSC_ACCZ_P a_e [cm/s^2] (+ the I and D terms),
thrust = T throttle with T the vehicle's thrust per unit of throttle [N].
This law writes u = m x (the PID's output in m/s^2), so its gains are
ArduPilot's times 0.1 T / m: ``psc_accz_p`` = 0.1 T/m PSC_ACCZ_P [-],
``psc_accz_i`` = 0.1 T/m PSC_ACCZ_I [1/s], ``psc_accz_d`` = 0.1 T/m
PSC_ACCZ_D [s], ``psc_accz_imax`` = 0.001 T/m PSC_ACCZ_IMAX [m/s^2];
``psc_posz_p`` and ``psc_velz_p`` [1/s] need no scaling, the pilot's limits
are ArduSub's divided by 100 (cm to m). T is the vehicle's whole range of
vertical thrust over the throttle's: ArduSub's throttle 0.5 is neutral and
0 and 1 the full thrust down and up, so T = 2 ``thrust_limit`` (200 N for
the ~100 N of a BlueROV2's two vertical T200s). ``ardusub_equal``'s gains
follow the tuning rule (:mod:`.tuning`): the three poles of the linearized
loop at -lambda. ``ardusub``'s are ArduSub's own defaults in ArduPilot's
units (AC_PosControl.cpp, the ArduSub block): POS_Z_P 3.0, VEL_Z_P 8.0,
ACC_Z_P 0.5, ACC_Z_I 0.1, ACC_Z_D 0, ACC_Z_IMAX 100, the acceleration
error filter ACC_Z_FILT_HZ 20 Hz and the velocity error filter
VEL_Z_FILT_HZ 5 Hz, converted by the rule above. Not modelled: the
jerk-limited path shaping of the pilot's input
(the reference of :mod:`.trajectory` is already smooth), the sqrt controller
beyond the position P's linear range, the input filter ACC_Z_FILT_HZ.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Tuple

from .elementwise import ops_for
from .schedule import NS, period_ns


class ArduSubCascade:
    """
    The depth-hold cascade at equal tuning: ``control(z, z_dot, ref, d_hat, z_ddot)``.

    d_hat is not used; the acceleration loop closes on the measured (IMU)
    z_ddot as it arrives, bias included. Floats (one vehicle) or arrays of
    shape (B,) (a batch).

    Parameters
    ----------
    values : mapping
        The scenario: ``mass``, ``control_rate``, ``thrust_limit`` and the
        cascade's ``psc_posz_p``, ``psc_velz_p``, ``psc_accz_p``, ``psc_accz_i``,
        ``psc_accz_d``, ``psc_accz_imax``, ``pilot_speed_up``,
        ``pilot_speed_dn``, ``pilot_accel_z`` (units in the module docstring).
    batch : int or None

    """

    name = 'ardusub_equal'
    needs_acceleration = True  # the acceleration loop closes on the IMU's z_ddot
    # Cut-offs of the velocity and acceleration error filters [Hz]; 0: none.
    velocity_filter_hz = acceleration_filter_hz = 0.0
    PARAMETERS = ('mass', 'control_rate', 'thrust_limit', 'psc_posz_p', 'psc_velz_p',
                  'psc_accz_p', 'psc_accz_i', 'psc_accz_d', 'psc_accz_imax', 'pilot_speed_up',
                  'pilot_speed_dn', 'pilot_accel_z')
    # What control() reads (elementwise.run_values) and carries per vehicle (run_state).
    RUN_VALUES = ('mass', 'dt', 'kp', 'kv', 'kpa', 'kia', 'kda', 'imax', 'speed_up', 'speed_dn',
                  'accel_max', 'accel_limit')
    RUN_STATE = ('integral', 'last_error')

    def __init__(self, values: Mapping[str, Any], batch=None):
        self.mass = float(values['mass'])
        self.dt = period_ns(values['control_rate']) / NS
        self.kp, self.kv, self.kpa, self.kia, self.kda, self.imax = self.gains(values)
        self.speed_up, self.speed_dn = (float(values['pilot_speed_up']),
                                        float(values['pilot_speed_dn']))
        self.accel_max = float(values['pilot_accel_z'])
        self.accel_limit = float(values['thrust_limit']) / self.mass  # saturation, as m/s^2
        self.batch = batch
        self.ops = ops_for(batch)
        self.reset()

    def gains(self, values: Mapping[str, Any]):
        """Return kp, kv [1/s], kpa [-], kia [1/s], kda [s], imax [m/s^2] (u = m x the PID)."""
        names = ('psc_posz_p', 'psc_velz_p', 'psc_accz_p', 'psc_accz_i', 'psc_accz_d',
                 'psc_accz_imax')
        return tuple(float(values[n]) for n in names)

    def reset(self) -> None:
        """Zero integral, no previous acceleration error."""
        self.integral = self.ops.zeros(self.batch)
        self.last_error = None

    def targets(self, z, z_dot, ref):
        """Return the limited targets z_dot_t [m/s], z_ddot_t [m/s^2] of the P loops."""
        ops = self.ops
        wanted = ref.z_dot + self.kp * (ref.z - z)
        z_dot_t = ops.clip(wanted, -self.speed_up, self.speed_dn)
        # The feed-forward is the velocity demand's derivative: none while it is held at a limit.
        feed_forward = ops.where(z_dot_t == wanted, ref.z_ddot, 0.0)
        z_ddot_t = ops.clip(feed_forward + self.kv * self.velocity_error(z_dot_t - z_dot),
                            -self.accel_max, self.accel_max)
        return z_dot_t, z_ddot_t

    def navigation(self, z, z_dot, z_ddot):
        """Return the depth, velocity and acceleration the loops close on: the sensors'."""
        return z, z_dot, z_ddot

    def velocity_error(self, error):
        """Return the velocity error the velocity P acts on: unfiltered."""
        return error

    def acceleration_error(self, error):
        """Return the acceleration error the PID acts on: unfiltered."""
        return error

    def control(self, z, z_dot, ref, d_hat, z_ddot=None):
        """Return u [N] and advance the acceleration PID by one control period."""
        if z_ddot is None:
            raise ValueError(f'the {self.name} law needs the measured acceleration z_ddot')
        ops = self.ops
        z, z_dot, z_ddot = self.navigation(z, z_dot, z_ddot)
        a_e = self.acceleration_error(self.targets(z, z_dot, ref)[1] - z_ddot)
        integral = ops.clip(self.integral + self.kia * self.dt * a_e, -self.imax, self.imax)
        pd = self.kpa * a_e
        if self.last_error is not None:  # ACC_Z_D's term, where it is not 0
            pd = ops.where(self.kda != 0.0, pd + self.kda * (a_e - self.last_error) / self.dt, pd)
        self.last_error = a_e
        a = pd + integral
        # The motors' limit stops the integrator in the direction that saturates them.
        windup = (abs(a) > self.accel_limit) & (a_e * a > 0.0)
        self.integral = ops.where(windup, self.integral, integral)
        return self.mass * ops.where(windup, pd + self.integral, a)


def lowpass_alpha(cutoff_hz: float, dt: float) -> float:
    """
    Return ArduPilot's first-order low-pass factor dt / (dt + 1/(2 pi f_c)) (0 Hz: no filter).

    y <- y + alpha (x - y) per sample, as AP_Math's calc_lowpass_alpha_dt.
    """
    if cutoff_hz <= 0.0:
        return 1.0
    return dt / (dt + 1.0 / (2.0 * math.pi * cutoff_hz))


def navigation_gains(time_constant: float) -> Tuple[float, float, float]:
    """
    Return k1, k2, k3 of the third-order complementary filter with time constant tau [s].

    The filter's error polynomial s^3 + k1 s^2 + k2 s + k3 = (s + 1/tau)^3:
    k1 = 3/tau, k2 = 3/tau^2, k3 = 1/tau^3 (ArduPilot's AP_InertialNav did
    the same with INAV_TC_Z).
    """
    w = 1.0 / time_constant
    return 3.0 * w, 3.0 * w * w, w * w * w


class ArduSub(ArduSubCascade):
    """
    ArduSub's depth hold as a BlueROV2 flies it: its default gains, filters and bias estimate.

    The cascade of :class:`ArduSubCascade` with

    * the gains in ArduPilot's units (``ardusub_posz_p`` ... ``ardusub_accz_imax``),
      scaled by T = 2 ``thrust_limit`` (module docstring): kpa = 0.1 T/m ACC_Z_P,
      kia = 0.1 T/m ACC_Z_I, imax = 0.001 T/m ACC_Z_IMAX;
    * the error filters of its PIDs: the velocity error at ``ardusub_velz_filt_hz``,
      the acceleration error at ``ardusub_accz_filt_hz`` (AC_PID's FLTE);
    * a navigation filter in place of the raw sensors: depth and velocity from
      the measured depth and the IMU's z_ddot, with the accelerometer's bias
      estimated and removed, a third-order complementary filter of time
      constant ``ardusub_nav_time_constant``:
      e = z_m - z^, b^ <- b^ - k3 e dt, v^ <- v^ + (a_m - b^ + k2 e) dt,
      z^ <- z^ + (v^ + k1 e) dt. A constant bias b is matched exactly in steady
      state (b^ -> b, e -> 0), so the depth it holds does not depend on b, as
      ArduPilot's EKF removes its accelerometer bias estimate before
      AC_PosControl sees the acceleration.
    """

    name = 'ardusub'
    PARAMETERS = ('mass', 'control_rate', 'thrust_limit', 'ardusub_posz_p', 'ardusub_velz_p',
                  'ardusub_accz_p', 'ardusub_accz_i', 'ardusub_accz_d', 'ardusub_accz_imax',
                  'ardusub_velz_filt_hz', 'ardusub_accz_filt_hz', 'ardusub_nav_time_constant',
                  'pilot_speed_up', 'pilot_speed_dn', 'pilot_accel_z')
    RUN_VALUES = ('alpha_v', 'alpha_a', 'k1', 'k2', 'k3')
    RUN_STATE = ('nav', 'v_error', 'a_error')

    def __init__(self, values: Mapping[str, Any], batch=None):
        super().__init__(values, batch)
        self.velocity_filter_hz = float(values['ardusub_velz_filt_hz'])
        self.acceleration_filter_hz = float(values['ardusub_accz_filt_hz'])
        self.alpha_v = lowpass_alpha(self.velocity_filter_hz, self.dt)
        self.alpha_a = lowpass_alpha(self.acceleration_filter_hz, self.dt)
        self.k1, self.k2, self.k3 = navigation_gains(float(values['ardusub_nav_time_constant']))

    def gains(self, values: Mapping[str, Any]):
        """Return ArduSub's gains, from ArduPilot's units with T = 2 thrust_limit."""
        scale = 0.1 * 2.0 * float(values['thrust_limit']) / float(values['mass'])
        return (float(values['ardusub_posz_p']), float(values['ardusub_velz_p']),
                scale * float(values['ardusub_accz_p']), scale * float(values['ardusub_accz_i']),
                scale * float(values['ardusub_accz_d']),
                0.01 * scale * float(values['ardusub_accz_imax']))

    def reset(self) -> None:
        """Zero integral and filters; the navigation filter starts on the first sample."""
        super().reset()
        self.nav = None  # (z^, v^, b^)
        self.v_error = self.a_error = None

    def navigation(self, z, z_dot, z_ddot):
        """Return z^, v^ [m, m/s] and the bias-corrected acceleration a_m - b^ [m/s^2]."""
        if self.nav is None:  # at rest on the first depth, no bias known
            self.nav = (z, z_dot, self.ops.zeros(self.batch))
        z_hat, v_hat, b_hat = self.nav
        dt, e = self.dt, z - z_hat
        b_hat = b_hat - self.k3 * e * dt
        v_hat = v_hat + (z_ddot - b_hat + self.k2 * e) * dt
        z_hat = z_hat + (v_hat + self.k1 * e) * dt
        self.nav = (z_hat, v_hat, b_hat)
        return z_hat, v_hat, z_ddot - b_hat

    @property
    def bias_estimate(self):
        """Return the navigation filter's accelerometer bias estimate [m/s^2] (0 before)."""
        return 0.0 if self.nav is None else self.nav[2]

    def velocity_error(self, error):
        """Return the velocity error through VEL_Z's error filter."""
        self.v_error = error if self.v_error is None else (
            self.v_error + self.alpha_v * (error - self.v_error))
        return self.v_error

    def acceleration_error(self, error):
        """Return the acceleration error through ACC_Z's error filter."""
        self.a_error = error if self.a_error is None else (
            self.a_error + self.alpha_a * (error - self.a_error))
        return self.a_error
