"""
ArduSub's depth hold: ArduPilot's AC_PosControl z axis as a law of this package.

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
are ArduSub's divided by 100 (cm to m). ArduPilot's defaults (POS_Z_P 1,
VEL_Z_P 5, ACC_Z_P 0.5, ACC_Z_I 1, IMAX 800) on a BlueROV2 (T = 200 N per
unit of throttle: throttle 0.5 is neutral and 1 the ~100 N of its two
vertical T200s; m = 11.5 kg) are psc_accz_p = 0.87, psc_accz_i = 1.74 1/s,
psc_accz_imax = 13.9 m/s^2. The package's defaults instead follow the
tuning rule (:mod:`.tuning`): the three poles of the linearized loop at
-lambda. Not modelled: the jerk-limited path shaping of the pilot's input
(the reference of :mod:`.trajectory` is already smooth), the sqrt controller
beyond the position P's linear range, the input filter ACC_Z_FILT_HZ.
"""

from __future__ import annotations

from typing import Any, Mapping

from .elementwise import ops_for
from .schedule import NS, period_ns


class ArduSub:
    """
    ArduSub's depth-hold cascade: ``control(z, z_dot, ref, d_hat, z_ddot)``; d_hat unused.

    Floats (one vehicle) or arrays of shape (B,) (a batch).

    Parameters
    ----------
    values : mapping
        The scenario: ``mass``, ``control_rate``, ``thrust_limit`` and the
        cascade's ``psc_posz_p``, ``psc_velz_p``, ``psc_accz_p``, ``psc_accz_i``,
        ``psc_accz_d``, ``psc_accz_imax``, ``pilot_speed_up``,
        ``pilot_speed_dn``, ``pilot_accel_z`` (units in the module docstring).
    batch : int or None

    """

    name = 'ardusub'
    needs_acceleration = True  # the acceleration loop closes on the IMU's z_ddot
    PARAMETERS = ('mass', 'control_rate', 'thrust_limit', 'psc_posz_p', 'psc_velz_p',
                  'psc_accz_p', 'psc_accz_i', 'psc_accz_d', 'psc_accz_imax', 'pilot_speed_up',
                  'pilot_speed_dn', 'pilot_accel_z')

    def __init__(self, values: Mapping[str, Any], batch=None):
        self.mass = float(values['mass'])
        self.kp, self.kv = float(values['psc_posz_p']), float(values['psc_velz_p'])
        self.kpa, self.kia = float(values['psc_accz_p']), float(values['psc_accz_i'])
        self.kda, self.imax = float(values['psc_accz_d']), float(values['psc_accz_imax'])
        self.speed_up, self.speed_dn = (float(values['pilot_speed_up']),
                                        float(values['pilot_speed_dn']))
        self.accel_max = float(values['pilot_accel_z'])
        self.dt = period_ns(values['control_rate']) / NS
        self.accel_limit = float(values['thrust_limit']) / self.mass  # saturation, as m/s^2
        self.batch = batch
        self.ops = ops_for(batch)
        self.reset()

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
        z_ddot_t = ops.clip(feed_forward + self.kv * (z_dot_t - z_dot), -self.accel_max,
                            self.accel_max)
        return z_dot_t, z_ddot_t

    def control(self, z, z_dot, ref, d_hat, z_ddot=None):
        """Return u [N] and advance the acceleration PID by one control period."""
        if z_ddot is None:
            raise ValueError('the ardusub law needs the measured acceleration z_ddot')
        ops = self.ops
        a_e = self.targets(z, z_dot, ref)[1] - z_ddot
        integral = ops.clip(self.integral + self.kia * self.dt * a_e, -self.imax, self.imax)
        pd = self.kpa * a_e
        if self.kda and self.last_error is not None:
            pd = pd + self.kda * (a_e - self.last_error) / self.dt
        self.last_error = a_e
        a = pd + integral
        # The motors' limit stops the integrator in the direction that saturates them.
        windup = (abs(a) > self.accel_limit) & (a_e * a > 0.0)
        self.integral = ops.where(windup, self.integral, integral)
        return self.mass * ops.where(windup, pd + self.integral, a)
