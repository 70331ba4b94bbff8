"""
The control laws: the paper's Eq. 4, and the baselines it is compared with.

Feedback linearization, Eq. 4: u = m (z_ddot_d - 2 lam e_dot - lam^2 e) + d_hat.

e = z - z_d is the tracking error z~ (Alg. 1 line 6). The paper's Algs. 1-2
write z_dot where Eq. 4 has e_dot; we follow Eq. 4 (and Alg. 3). With the
estimate error d~ = d - d_hat bounded by eps, the error converges to
|e| <= eps/(m lam^2) (Tanaka, Fernandes and Bessa, 2013). The baselines
(a PID, sliding mode, ArduSub's depth hold in :mod:`.ardusub`) are chosen by
name through :data:`LAWS`; their default gains follow one tuning rule
(:mod:`.tuning`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Tuple

from .ardusub import ArduSub, ArduSubCascade
from .elementwise import ops_for
from .schedule import NS, period_ns


@dataclass(frozen=True)
class LawParams:
    """mass m [kg] of the model, gain lam [1/s] > 0."""

    mass: float
    lam: float

    @classmethod
    def from_values(cls, v: Mapping[str, Any]) -> 'LawParams':
        return cls(v['mass'], v['lambda'])


def tracking_error(z, z_dot, ref):
    """(e, e_dot) = (z - z_d, z_dot - z_dot_d)."""
    return z - ref.z, z_dot - ref.z_dot


def sliding_variable(e, e_dot, lam: float):
    """Return sigma = e_dot + lam e, the input of the RBF networks (Alg. 3 lines 7, 13)."""
    return e_dot + lam * e


def control(z, z_dot, ref, d_hat, params: LawParams):
    """Thrust u [N] of Eq. 4 for state (z, z_dot), reference ``ref`` and estimate d_hat [N]."""
    e, e_dot = tracking_error(z, z_dot, ref)
    lam = params.lam
    return params.mass * (ref.z_ddot - 2.0 * lam * e_dot - lam * lam * e) + d_hat


class FeedbackLinearization:
    """
    The paper's law, Eq. 4, as a registered law: ``control(z, z_dot, ref, d_hat, z_ddot)``.

    Every law has that call (once per control tick) and ``reset()``; floats
    (one vehicle) or arrays of shape (B,) (a batch). ``z_ddot``, the measured
    acceleration, is needed by a law whose ``needs_acceleration`` is true
    (ArduSub's acceleration loop) and may be omitted (None) for the others.

    Examples
    --------
    With config/default.yaml's m = 50 kg and lambda = 1/s, 0.1 m below a
    resting reference and d_hat = 2 N, Eq. 4 gives 50 (-0.1) + 2 = -3 N:

    >>> from rov_depth_control.core.params import load_scenario
    >>> from rov_depth_control.core.trajectory import Reference
    >>> fl = FeedbackLinearization(load_scenario())
    >>> rest = Reference(z=0.0, z_dot=0.0, z_ddot=0.0)
    >>> round(fl.control(z=0.1, z_dot=0.0, ref=rest, d_hat=2.0), 9)
    -3.0

    A batch of two vehicles, 0.1 m below and above:

    >>> import numpy as np
    >>> u = fl.control(np.array([0.1, -0.1]), np.zeros(2), rest, np.zeros(2))
    >>> np.round(u, 9).tolist()
    [-5.0, 5.0]

    """

    name = 'feedback_linearization'
    needs_acceleration = False
    PARAMETERS = ('mass', 'lambda')
    # What control() reads (elementwise.run_values): the compiled engine's names.
    RUN_VALUES = ('mass', 'lam')

    def __init__(self, values: Mapping[str, Any], batch=None):
        self.params = LawParams.from_values(values)
        self.mass, self.lam = self.params.mass, self.params.lam

    def reset(self) -> None:
        """Nothing to forget: Eq. 4 has no state."""

    def control(self, z, z_dot, ref, d_hat, z_ddot=None):
        """Return u of Eq. 4 [N] (``z_ddot``, the measured acceleration, is not used)."""
        return control(z, z_dot, ref, d_hat, self)  # self: its mass and lam, as LawParams


class Pid:
    """
    The textbook PID on the depth error, with Eq. 4's acceleration feed-forward and anti-windup.

    u = m z_ddot_d - K_D e_dot - K_P e - K_I integral(e). Tuning rule (equal
    bandwidth, :mod:`.tuning`): on the nominal m z_ddot = u the error obeys
    m e''' + K_D e'' + K_P e' + K_I e = 0, and K_D = 3 m w, K_P = 3 m w^2,
    K_I = m w^3 put its three poles at -w (``pid_bandwidth``, lambda by
    default), as Eq. 4 puts its two at -lambda. Anti-windup by clamping: the
    integral does not grow while the command is beyond the thrust limit and
    the error pushes it further. No model of the drag or of F_ext: the
    integral removes a constant force in steady state. d_hat is not used.
    """

    name = 'pid'
    needs_acceleration = False
    PARAMETERS = ('mass', 'pid_bandwidth', 'control_rate', 'thrust_limit')
    RUN_VALUES = ('mass', 'kd', 'kp', 'ki', 'dt', 'limit')
    RUN_STATE = ('integral',)  # per vehicle, carried from tick to tick

    def __init__(self, values: Mapping[str, Any], batch=None):
        m, w = float(values['mass']), float(values['pid_bandwidth'])
        self.mass = m
        self.kd, self.kp, self.ki = 3.0 * m * w, 3.0 * m * w * w, m * w * w * w
        self.dt = period_ns(values['control_rate']) / NS
        self.limit = float(values['thrust_limit'])
        self.batch = batch
        self.ops = ops_for(batch)
        self.reset()

    def reset(self) -> None:
        """Zero integral."""
        self.integral = self.ops.zeros(self.batch)

    def control(self, z, z_dot, ref, d_hat, z_ddot=None):
        """Return u [N] and advance the integral K_I integral(e) by one control period."""
        e, e_dot = tracking_error(z, z_dot, ref)
        pd = self.mass * ref.z_ddot - self.kd * e_dot - self.kp * e
        integral = self.integral + self.ki * self.dt * e
        u = pd - integral
        windup = (abs(u) > self.limit) & (e * u < 0.0)
        self.integral = self.ops.where(windup, self.integral, integral)
        return self.ops.where(windup, pd - self.integral, u)


class SlidingMode:
    """
    Sliding-mode control with a boundary layer (Slotine and Li, ch. 7) on sigma = e_dot + lam e.

    u = m (z_ddot_d - lam e_dot) + c z_dot|z_dot| - K sat(sigma / phi), with the
    nominal m and c. Inside the layer |sigma| < phi the switching term is the
    linear -K sigma / phi, so a force mismatch |d~| <= D < K leaves
    |sigma| <= D phi / K < phi, hence |e| <= phi / lam once settled. Inside
    the layer the error obeys m e'' + (m lam + K/phi) e' + (K/phi) lam e = d~:
    poles -lam and -K/(m phi). Tuning rule (equal bandwidth, :mod:`.tuning`):
    K/phi = m lam puts both at -lambda, as Eq. 4's, and the law inside its
    layer is then Eq. 4 with the nominal drag model c z_dot|z_dot| as d_hat;
    it differs only outside the layer, where the feedback saturates at K.
    d_hat is not used.
    """

    name = 'sliding_mode'
    needs_acceleration = False
    PARAMETERS = ('mass', 'drag_coefficient', 'lambda', 'smc_gain', 'smc_boundary')
    RUN_VALUES = ('mass', 'drag', 'lam', 'gain', 'boundary')

    def __init__(self, values: Mapping[str, Any], batch=None):
        self.mass, self.drag = float(values['mass']), float(values['drag_coefficient'])
        self.lam = float(values['lambda'])
        self.gain, self.boundary = float(values['smc_gain']), float(values['smc_boundary'])
        self.ops = ops_for(batch)

    def reset(self) -> None:
        """Nothing to forget: the law has no state."""

    def control(self, z, z_dot, ref, d_hat, z_ddot=None):
        """Return u [N]."""
        e, e_dot = tracking_error(z, z_dot, ref)
        s = sliding_variable(e, e_dot, self.lam)
        switching = self.gain * self.ops.clip(s / self.boundary, -1.0, 1.0)
        return (self.mass * (ref.z_ddot - self.lam * e_dot) + self.drag * z_dot * abs(z_dot)
                - switching)


LAWS = {cls.name: cls for cls in (FeedbackLinearization, Pid, SlidingMode, ArduSub,
                                  ArduSubCascade)}
# Every scenario name a built-in law reads (each law's PARAMETERS), in a stable order.
PARAMETERS = tuple(dict.fromkeys(n for cls in LAWS.values() for n in cls.PARAMETERS))


def registry():
    """Return every law class by name: the built-in ones, then the installed plugins'."""
    from . import plugins  # here: plugins imports params, which imports this module
    found = plugins.registry().laws
    return {**LAWS, **{n: p.cls for n, p in found.items()}} if found else LAWS


def parameters(name: str) -> Tuple[str, ...]:
    """Return the scenario names law ``name`` reads (PARAMETERS, a plugin's NEW_PARAMETERS)."""
    cls = LAWS[name] if name in LAWS else registry()[name]
    return tuple(dict.fromkeys(tuple(cls.PARAMETERS) + tuple(
        p.name for p in getattr(cls, 'NEW_PARAMETERS', ()))))


def all_parameters() -> Tuple[str, ...]:
    """Return every scenario name a law reads, the plugins' included."""
    return tuple(dict.fromkeys(n for name in registry() for n in parameters(name)))


def make_law(values: Mapping[str, Any], batch=None):
    """
    Build the law named by ``values['law']`` (a name of :func:`registry`); others are refused.

    Parameters
    ----------
    values : mapping
        Scenario parameters (see :mod:`.params`): the law's name and its gains.
    batch : int or None
        None for one vehicle on floats, B for B vehicles on arrays of shape (B,).

    Returns
    -------
    FeedbackLinearization, Pid, SlidingMode, ArduSub, ArduSubCascade or a plugin's law

    Raises
    ------
    ValueError
        ``values['law']`` is no law's name (the message lists the known ones).
    PluginError
        It names an installed plugin that was left out, or whose constructor raised.

    Examples
    --------
    >>> from rov_depth_control.core.params import load_scenario
    >>> values = load_scenario()
    >>> make_law(values).name
    'feedback_linearization'
    >>> make_law(dict(values, law='sliding_mode'), batch=8).name
    'sliding_mode'
    >>> make_law(dict(values, law='lqr'))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: unknown law 'lqr' (known: feedback_linearization, pid, sliding_mode...)

    """
    name = values['law']
    cls = LAWS.get(name)
    if cls is not None:
        return cls(values, batch)
    from . import plugins
    reg = plugins.registry()
    plugin = reg.laws.get(name)
    if plugin is None:
        why = reg.problem('law', name)  # an installed plugin left out, and why
        if why:
            raise plugins.PluginError(why)
        raise ValueError(f"unknown law '{name}' (known: {', '.join(registry())})")
    return plugins.built(plugin, values, batch)
