"""
Scenario parameters: one table of names, types, ranges and descriptions.

The same names are ROS 2 parameters of the nodes and keys of the
``rov-depth simulate --params-file`` YAML, so one scenario file drives both.
Default values are not written here: they live in ``config/default.yaml``
(installed to ``share/rov_depth_control/config``), read by :func:`defaults`.
"""

from __future__ import annotations

from collections.abc import Mapping as _Mapping
import math
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Tuple

from . import variations
from .estimators import ESTIMATORS
from .law import LAWS as LAW_REGISTRY
from .training import ESTIMATOR_THRUSTS
from ..param_spec import ParamSpec


class ParameterError(ValueError):
    """A scenario value is missing, unknown, of the wrong type or out of range."""


# The registries' names: the parameters accept exactly what the registries build.
ESTIMATOR_KINDS = tuple(ESTIMATORS)
LAWS = tuple(LAW_REGISTRY)
TRAJECTORIES = ('cosine', 'steps')

_SPECS = (
    # Plant, Eq. 2 (Section "Numerical results" gives m, c, sigma and the rates).
    ParamSpec('mass', 'float', 'nominal ROV mass m of Eq. 2, used by the laws and estimators '
              '[kg]', 0.0, 1e5, True),
    ParamSpec('drag_coefficient', 'float', 'nominal quadratic drag coefficient c of Eq. 2 [kg/m]',
              0.0, 1e6),
    # The world a scenario sets: the plant may differ from the nominal model.
    ParamSpec('plant_mass_scale', 'float', "the plant's true mass over the nominal mass [-]",
              0.0, 100.0, True),
    ParamSpec('plant_drag_scale', 'float',
              "the plant's true drag coefficient over the nominal one [-]", 0.0, 100.0),
    ParamSpec('external_force', 'float',
              'constant unmodelled force on the vehicle, positive down [N]', -1e5, 1e5),
    ParamSpec('payload_force', 'float',
              'force of a payload carried from payload_pickup_time until payload_drop_time, '
              'positive down (its weight in water) [N]', -1e5, 1e5),
    ParamSpec('payload_pickup_time', 'float', 'time the payload is picked up [s]', 0.0, 1e6),
    ParamSpec('payload_drop_time', 'float', 'time the payload is dropped [s]', 0.0, 1e6),
    ParamSpec('wave_force_amplitude', 'float',
              'amplitude of a sinusoidal heave force (waves, swell) [N]', 0.0, 1e5),
    ParamSpec('wave_period', 'float', 'period of the sinusoidal heave force [s]',
              0.0, 1e6, True),
    ParamSpec('thruster_time_constant', 'float',
              'first-order lag of the thrusters (0: thrust follows the command at once) [s]',
              0.0, 100.0),
    ParamSpec('thruster_deadband', 'float',
              'dead zone of the thrusters: a command u gives sign(u) max(|u| - deadband, 0) '
              'before saturation (0: none) [N]', 0.0, 1e6),
    ParamSpec('thruster_rate_limit', 'float',
              'largest rate of change of the applied thrust (0: none) [N/s]', 0.0, 1e9),
    ParamSpec('depth_sensor_rate', 'float',
              'pressure-sensor rate; depth, velocity and acceleration then come from a '
              'g-h-k filter of its readings (0: the exact state at the plant rate) [Hz]',
              0.0, 1e5),
    ParamSpec('depth_sensor_noise', 'float', 'std of the pressure-sensor depth noise [m]',
              0.0, 100.0),
    ParamSpec('depth_sensor_resolution', 'float',
              "quantization step of the measured depth (a sensor's integer output; "
              '0: none) [m]', 0.0, 100.0),
    ParamSpec('accelerometer_noise', 'float',
              'std of the white noise the IMU adds to the measured z_ddot, per plant sample '
              '(besides noise_std, which is in the dynamics) [m/s^2]', 0.0, 100.0),
    ParamSpec('accelerometer_bias', 'float',
              'constant bias of the measured z_ddot, positive down [m/s^2]', -100.0, 100.0),
    ParamSpec('measurement_delay', 'float',
              'every sensor sample (the IMU, the depth) reaches the controller and the '
              'estimator this late; a multiple of the plant period [s]', 0.0, 10.0),
    ParamSpec('depth_sensor_delay', 'float',
              "the depth reading's latency beyond measurement_delay (its conversion, the "
              "driver's averaging); a multiple of the plant period [s]", 0.0, 10.0),
    ParamSpec('depth_sensor_conversions', 'int',
              'conversions averaged into each depth reading, spread evenly over its period '
              '(ArduPilot averages the MS5837 conversions since its last read); their '
              'number must divide the plant samples per reading [-]', 1, 100000),
    ParamSpec('command_delay', 'float',
              "the thrust command reaches the thrusters this late (a topside loop's link); "
              'a multiple of the plant period [s]', 0.0, 10.0),
    ParamSpec('thruster_curve', 'float',
              'q: past the dead zone the thrust is L ((1 - q) x + q x^2) of the command '
              'fraction x of the limit L (0: linear) [-]', 0.0, 1.0),
    ParamSpec('thruster_reverse_ratio', 'float',
              'upward (negative) thrust over downward thrust for the same command: a '
              'propeller is weaker in reverse (1: symmetric) [-]', 0.0, 1.0, True),
    ParamSpec('depth_filter_theta', 'float',
              'fading-memory factor theta of the critically damped g-h-k depth filter '
              '(closer to 1: smoother, slower) [-]', 0.0, 1.0, True),
    ParamSpec('noise_std', 'float',
              'std of the Gaussian noise added to the acceleration z_ddot [m/s^2]', 0.0, 100.0),
    ParamSpec('plant_rate', 'float', 'plant integration (RK4) and state publication rate [Hz]',
              0.0, 1e5, True),
    ParamSpec('initial_depth', 'float', 'initial depth z(0), positive down [m]', -1e4, 1e4),
    ParamSpec('initial_velocity', 'float', 'initial heave velocity z_dot(0) [m/s]', -100.0, 100.0),
    ParamSpec('thrust_limit', 'float', 'actuator saturation |u| <= thrust_limit [N]',
              0.0, 1e6, True),
    ParamSpec('seed', 'int', 'seed of the plant noise generator', 0, 2**63 - 1),
    # Reference: the paper's z_d = A (1 - cos(2 pi t / T)), or setpoint steps.
    ParamSpec('trajectory', 'str', "reference: the paper's cosine, or setpoint steps",
              choices=TRAJECTORIES),
    ParamSpec('setpoint_times', 'float_array', 'steps: times the pilot commands a depth [s]'),
    ParamSpec('setpoint_depths', 'float_array',
              'steps: depth commanded at each setpoint time (0 m before the first) [m]'),
    ParamSpec('reference_bandwidth', 'float',
              'steps: natural frequency of the critically damped reference model that shapes '
              'each step into z_d, z_dot_d, z_ddot_d [rad/s]', 0.0, 1e3, True),
    ParamSpec('trajectory_amplitude', 'float', 'amplitude A of z_d = A(1 - cos(2 pi t/T)) [m]',
              -1e3, 1e3),
    ParamSpec('trajectory_period', 'float', 'period T of the reference trajectory [s]',
              0.0, 1e6, True),
    # FL law, Eq. 4.
    ParamSpec('lambda', 'float', 'FL gain lambda > 0 in Eq. 4 [1/s]', 0.0, 1e3, True),
    ParamSpec('control_rate', 'float', 'FL law and reference sampling rate [Hz]', 0.0, 1e5, True),
    # Baseline laws (core/law.py).
    ParamSpec('law', 'str', 'control law of the controller node', choices=LAWS),
    ParamSpec('pid_bandwidth', 'float',
              "pid: the error's three poles at -pid_bandwidth (K_D = 3 m w, K_P = 3 m w^2, "
              'K_I = m w^3; equal tuning: lambda) [rad/s]', 0.0, 1e4, True),
    ParamSpec('smc_gain', 'float', 'sliding_mode: switching gain K [N]', 0.0, 1e6),
    ParamSpec('smc_boundary', 'float',
              'sliding_mode: boundary-layer width phi of sigma; inside it the law is linear '
              'with gain K/phi [m/s]', 0.0, 1e3, True),
    # ArduSub's depth hold (core/ardusub.py): ArduPilot's names, SI units, scaled to the vehicle.
    ParamSpec('psc_posz_p', 'float', 'ardusub: position P gain PSC_POSZ_P [1/s]',
              0.0, 1e3, True),
    ParamSpec('psc_velz_p', 'float', 'ardusub: velocity P gain PSC_VELZ_P [1/s]',
              0.0, 1e3, True),
    ParamSpec('psc_accz_p', 'float',
              'ardusub: acceleration P gain, thrust / (m x acceleration error) '
              '(0.1 T/m PSC_ACCZ_P) [-]', 0.0, 1e3),
    ParamSpec('psc_accz_i', 'float', 'ardusub: acceleration I gain (0.1 T/m PSC_ACCZ_I) [1/s]',
              0.0, 1e4),
    ParamSpec('psc_accz_d', 'float', 'ardusub: acceleration D gain (0.1 T/m PSC_ACCZ_D) [s]',
              0.0, 1e3),
    ParamSpec('psc_accz_imax', 'float',
              'ardusub: limit of the acceleration integrator (0.001 T/m PSC_ACCZ_IMAX) [m/s^2]',
              0.0, 1e4, True),
    # ArduSub as flown (core/ardusub.py ArduSub): ArduPilot's own units and defaults.
    ParamSpec('ardusub_posz_p', 'float', 'ardusub: PSC_POSZ_P (ArduSub default 3.0) [1/s]',
              0.0, 1e3, True),
    ParamSpec('ardusub_velz_p', 'float', 'ardusub: PSC_VELZ_P (ArduSub default 8.0) [1/s]',
              0.0, 1e3, True),
    ParamSpec('ardusub_accz_p', 'float',
              'ardusub: PSC_ACCZ_P, throttle per 1000 cm/s^2 of acceleration error (ArduSub '
              'default 0.5) [-]', 0.0, 1e3),
    ParamSpec('ardusub_accz_i', 'float', 'ardusub: PSC_ACCZ_I (ArduSub default 0.1) [1/s]',
              0.0, 1e4),
    ParamSpec('ardusub_accz_d', 'float', 'ardusub: PSC_ACCZ_D (ArduSub default 0) [s]',
              0.0, 1e3),
    ParamSpec('ardusub_accz_imax', 'float',
              'ardusub: PSC_ACCZ_IMAX, in 0.001 throttle (ArduSub default 100) [-]',
              0.0, 1e4, True),
    ParamSpec('ardusub_velz_filt_hz', 'float',
              'ardusub: cut-off of the velocity error filter (ArduSub 5; 0: none) [Hz]',
              0.0, 1e4),
    ParamSpec('ardusub_accz_filt_hz', 'float',
              'ardusub: cut-off of the acceleration error filter PSC_ACCZ_FLTE (ArduSub 20; '
              '0: none) [Hz]', 0.0, 1e4),
    ParamSpec('ardusub_nav_time_constant', 'float',
              'ardusub: time constant of the navigation filter that fuses depth and IMU and '
              'estimates the accelerometer bias [s]', 0.0, 1e4, True),
    ParamSpec('pilot_speed_up', 'float', 'ardusub: largest climb rate PILOT_SPEED_UP [m/s]',
              0.0, 100.0, True),
    ParamSpec('pilot_speed_dn', 'float', 'ardusub: largest descent rate PILOT_SPEED_DN [m/s]',
              0.0, 100.0, True),
    ParamSpec('pilot_accel_z', 'float',
              'ardusub: largest vertical acceleration PILOT_ACCEL_Z [m/s^2]', 0.0, 1e3, True),
    ParamSpec('indi_delay', 'float',
              "indi: the sensors' latency INDI delays u by, to pair it with the z_ddot it "
              'caused; a multiple of the control period [s]', 0.0, 10.0),
    ParamSpec('indi_filter_cutoff', 'float',
              'indi: cut-off of the first-order low-pass filter on u and z_ddot alike '
              '(0: none) [Hz]', 0.0, 1e5),
    ParamSpec('observer_cutoff', 'float',
              'disturbance_observer: cut-off of its first-order low-pass filter [Hz]',
              0.0, 1e5, True),
    # Estimators, Algs. 1-3.
    ParamSpec('estimator', 'str', 'disturbance estimator kind', choices=ESTIMATOR_KINDS),
    ParamSpec('estimator_thrust', 'str',
              "the u of the estimators' target u - m z_ddot: the thrust the thrusters "
              'applied (a vehicle that measures it) or the command', choices=ESTIMATOR_THRUSTS),
    ParamSpec('learning_rate', 'float',
              'normalized learning rate eta of the inner training loop (Eq. 7), 0 < eta < 2',
              0.0, 1.999, True),
    ParamSpec('train_threshold', 'float',
              'inner loop stops when e = (f - y)^2/2 <= threshold (Algs. 1-2, 1e-3 in the paper)',
              0.0, 1e6, True),
    ParamSpec('train_max_iterations', 'int', 'cap on inner training iterations per sample',
              1, 100000),
    ParamSpec('rbf_centers', 'float_array', 'centers c_i of the Gaussian RBFs, Eq. 11 [m/s]'),
    ParamSpec('rbf_width', 'float', 'length-scale gamma of the Gaussian RBFs, Eq. 11 [m/s]',
              0.0, 1e3, True),
    ParamSpec('pinv_regularization', 'float', 'regularization phi of Eq. 9', 0.0, 1e6),
    ParamSpec('pinv_window', 'int', 'number of recent samples (rows of G, Eq. 10) kept for Alg. 3',
              1, 100000),
    ParamSpec('weight_limit', 'float', 'estimator weights are clipped to |w_i| <= weight_limit',
              0.0, 1e9, True),
    # Experiment.
    ParamSpec('duration', 'float', 'simulated duration of one experiment [s]', 0.0, 1e6, True),
)

# Per-seed vehicles (core/variations.py): a spread per parameter it may vary.
_SPECS += tuple(ParamSpec(variations.spread_name(n), 'float',
                          f'per-seed spread of {n}: each seed flies it uniform on '
                          '[value - spread, value + spread] (0: every seed the same; '
                          f'unit of {n})', 0.0, 1e6) for n in variations.VARIED)

BUILTIN_SPECS: Dict[str, ParamSpec] = {s.name: s for s in _SPECS}


class _WithPlugins(_Mapping):
    """
    The built-in table with the installed plugins' parameters and names (core/plugins.py).

    Read through on every access: the plugins are found on first use, not at
    import, and :func:`.plugins.refresh` takes effect everywhere at once.
    """

    @staticmethod
    def _table() -> Mapping[str, ParamSpec]:
        from . import plugins  # here: plugins imports this module
        return plugins.registry().specs

    def __getitem__(self, name: str) -> ParamSpec:
        return self._table()[name]

    def __contains__(self, name) -> bool:
        return name in self._table()

    def __iter__(self):
        return iter(self._table())

    def __len__(self) -> int:
        return len(self._table())


SPECS: Mapping[str, ParamSpec] = _WithPlugins()


def validate(name: str, value: Any) -> Any:
    """Return ``value`` converted to the parameter's type, or raise :class:`ParameterError`."""
    spec = SPECS.get(name)
    if spec is None:
        raise ParameterError(f"unknown parameter '{name}' (known: {', '.join(sorted(SPECS))})")
    if name in ('estimator', 'law') and isinstance(value, str) and value not in spec.choices:
        from . import plugins
        why = plugins.registry().problem(name, value)  # an installed plugin left out
        if why:
            raise plugins.PluginError(why)
    return check_value(spec, value)


def check_value(spec: ParamSpec, value: Any) -> Any:
    """Return ``value`` converted to ``spec``'s type, or raise :class:`ParameterError`."""
    name = spec.name
    if spec.type == 'str':
        if not isinstance(value, str) or (spec.choices and value not in spec.choices):
            raise ParameterError(f"parameter '{name}' = {value!r} is not {spec.range_text()}")
        return value
    if spec.type == 'float_array':
        if not isinstance(value, (list, tuple)) or not value or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                for v in value):
            raise ParameterError(f"parameter '{name}' must be a non-empty list of finite numbers")
        return [float(v) for v in value]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"parameter '{name}' = {value!r} is not a number")
    if spec.type == 'int':
        if isinstance(value, float) and not value.is_integer():
            raise ParameterError(f"parameter '{name}' = {value!r} is not an integer")
        value = int(value)
    else:
        value = float(value)
        if not math.isfinite(value):
            raise ParameterError(f"parameter '{name}' = {value!r} is not finite")
    below = spec.low is not None and (value <= spec.low if spec.low_open else value < spec.low)
    above = spec.high is not None and value > spec.high
    if below or above:
        raise ParameterError(f"parameter '{name}' = {value!r} is out of range {spec.range_text()}")
    return value


def default_params_path() -> Path:
    """Locate ``config/default.yaml`` in a source checkout, a venv or a colcon install."""
    here = Path(__file__).resolve()
    candidates = [here.parents[2] / 'config' / 'default.yaml']
    candidates += [p / 'share' / 'rov_depth_control' / 'config' / 'default.yaml'
                   for p in here.parents]
    for c in candidates:
        if c.is_file():
            return c
    raise ParameterError('config/default.yaml of rov_depth_control not found '
                         '(is the package installed?)')


def scenario_names() -> Tuple[str, ...]:
    """Return the scenarios installed under ``config/scenarios/`` (file names without .yaml)."""
    return tuple(sorted(p.stem for p in (default_params_path().parent / 'scenarios').glob(
        '*.yaml')))


def scenario_file(name: str) -> Path:
    """
    Return the params file of scenario ``name``: an installed name, or a path to a YAML file.

    Unknown names are refused, listing the known ones.
    """
    if name.endswith(('.yaml', '.yml')):
        path = Path(name)
        if not path.is_file():
            raise ParameterError(f"scenario file '{name}' not found")
        return path
    path = default_params_path().parent / 'scenarios' / f'{name}.yaml'
    if not path.is_file():
        raise ParameterError(f"unknown scenario '{name}' (known: {', '.join(scenario_names())}; "
                             'or a path to a params file)')
    return path


def defaults() -> Dict[str, Any]:
    """
    Return the default scenario, from ``config/default.yaml``.

    Every parameter has a value there, but an installed plugin's, whose default is its own.
    """
    from . import plugins
    from .params_file import read_params_file  # it validates with this module's table
    values = read_params_file(default_params_path())
    values.update(plugins.registry().defaults)  # the plugins' own, which the file lacks
    missing = sorted(set(SPECS) - set(values))
    if missing:
        raise ParameterError(f"config/default.yaml lacks parameters: {', '.join(missing)}")
    return values


def load_scenario(params_file: Optional[Path | str] = None,
                  overrides: Optional[Mapping[str, Any]] = None) -> Dict[str, Any]:
    """Defaults, updated by a params file, updated by explicit overrides; all validated."""
    from .params_file import read_params_file
    values = defaults()
    if params_file is not None:
        values.update(read_params_file(params_file))
    for name, value in (overrides or {}).items():
        values[name] = validate(name, value)
    check_consistency(values)
    return values


def check_consistency(values: Mapping[str, Any]) -> None:
    """
    Check the constraints that involve more than one parameter.

    A node holds only the names it declares: a constraint is checked where all
    of its names are present.
    """
    def has(*names):
        return all(n in values for n in names)

    if has('plant_rate', 'control_rate') and values['plant_rate'] < values['control_rate']:
        raise ParameterError('plant_rate must be at least control_rate '
                             f"({values['plant_rate']} < {values['control_rate']})")
    if has('depth_sensor_rate', 'plant_rate') and values['depth_sensor_rate']:
        rate = values['depth_sensor_rate']
        ratio = values['plant_rate'] / rate
        if ratio < 1.0 or abs(ratio - round(ratio)) > 1e-9:
            raise ParameterError(f'depth_sensor_rate {rate:g} Hz must divide plant_rate '
                                 f"{values['plant_rate']:g} Hz (readings at plant samples)")
    for name in ('measurement_delay', 'depth_sensor_delay', 'command_delay'):
        if has(name, 'plant_rate') and values[name]:
            steps = values[name] * values['plant_rate']
            if abs(steps - round(steps)) > 1e-9:
                raise ParameterError(f'{name} {values[name]:g} s must be a multiple of the '
                                     f"plant period 1/{values['plant_rate']:g} s")
    if has('depth_sensor_conversions', 'depth_sensor_rate', 'plant_rate') and (
            values['depth_sensor_rate'] and values['depth_sensor_conversions'] > 1):
        n = values['depth_sensor_conversions']
        per_reading = round(values['plant_rate'] / values['depth_sensor_rate'])
        if per_reading % n:
            raise ParameterError(f'depth_sensor_conversions {n} must divide the {per_reading} '
                                 'plant samples per depth reading')
    if has('indi_delay', 'control_rate') and values['indi_delay']:
        ticks = values['indi_delay'] * values['control_rate']
        if abs(ticks - round(ticks)) > 1e-9:
            raise ParameterError(f"indi_delay {values['indi_delay']:g} s must be a multiple of "
                                 f"the control period 1/{values['control_rate']:g} s")
    if has('setpoint_times', 'setpoint_depths'):
        times, depths = values['setpoint_times'], values['setpoint_depths']
        if len(times) != len(depths):
            raise ParameterError(f'setpoint_times has {len(times)} entries, setpoint_depths '
                                 f'{len(depths)}: one depth per time')
        if times[0] < 0.0 or any(b <= a for a, b in zip(times, times[1:])):
            raise ParameterError('setpoint_times must be >= 0 and increasing')
    for name, spread in variations.spreads(values).items():
        if name not in values:
            continue  # a node that does not declare the parameter spread
        for x in (values[name] - spread, values[name] + spread):
            try:
                validate(name, x)
            except ParameterError:
                raise ParameterError(
                    f"parameter '{variations.spread_name(name)}' = {spread!r} lets '{name}' "
                    f'reach {x!r}, out of range {SPECS[name].range_text()}') from None
    if has('payload_pickup_time', 'payload_drop_time') and (
            values['payload_drop_time'] < values['payload_pickup_time']):
        raise ParameterError('payload_drop_time must not be before payload_pickup_time')
