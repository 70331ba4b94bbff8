"""The node executables' parameter handling, as a user meets it: subprocesses, real arguments."""

from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import domain_coordinator
import pytest
from rcl_interfaces.srv import GetParameters
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from rov_depth_control import topics
from rov_depth_control.core.params import SPECS
from rov_depth_control.ros.messages import msg_type
from rov_depth_control.ros.qos import STREAM_QOS

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
DEFAULT_YAML = ROOT / 'config' / 'default.yaml'


def _env(domain):
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')


# Params files of the refusal cases; {stem} in an argument is that file's path.
FILES = {
    'malformed.yaml': '/**:\n  ros__parameters:\n    mass: [1, 2\n',
    'not_ros.yaml': 'mass: 50.0\n',
    'bad_value.yaml': '/**:\n  ros__parameters:\n    trajectory_period: -1.0\n',
}
# case -> (executable, arguments, words the one error line must contain)
REFUSALS = {
    'mass_negative': ('plant', ['-p', 'mass:=-1'], ['mass', SPECS['mass'].range_text()]),
    'mass_zero': ('controller', ['-p', 'mass:=0.0'], ['mass', SPECS['mass'].range_text()]),
    'lambda_nan': ('controller', ['-p', 'lambda:=.nan'], ['lambda', 'not finite']),
    'rate_order': ('estimator', ['-p', 'plant_rate:=100.0'], ['plant_rate', 'control_rate']),
    'seed_not_int': ('plant', ['-p', 'seed:=1.5'], ['seed', 'integer']),
    'unknown_kind': ('estimator', ['-p', 'estimator:=bogus'],
                     ['estimator', 'bogus', 'perceptron', 'rbf_pinv']),
    'node_timeout': ('controller', ['-p', 'state_timeout:=0.0'],
                     ['state_timeout', '(0.0, 3600.0]']),
    'malformed_yaml': ('controller', ['--params-file', '{malformed}'],
                       ['malformed.yaml', 'not valid YAML', 'line 4']),
    'not_a_ros_file': ('trajectory', ['--params-file', '{not_ros}'],
                       ['not_ros.yaml', 'ros__parameters']),
    'file_value': ('trajectory', ['--params-file', '{bad_value}'],
                   ['trajectory_period', '-1.0', SPECS['trajectory_period'].range_text()]),
    'missing_file': ('plant', ['--params-file', '{absent}'], ['absent.yaml', 'cannot read']),
}


@pytest.fixture(scope='module')
def refused(tmp_path_factory):
    """Every refusal case started at once (each start costs ~1 s of interpreter and rcl)."""
    tmp = tmp_path_factory.mktemp('params')
    for name, text in FILES.items():
        (tmp / name).write_text(text)
    paths = {Path(name).stem: str(tmp / name) for name in list(FILES) + ['absent.yaml']}
    with domain_coordinator.domain_id() as domain:
        procs = {case: subprocess.Popen(
            [str(BIN / exe), '--ros-args', *(a.format_map(paths) for a in args)],
            env=_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for case, (exe, args, _) in REFUSALS.items()}
        results = {}
        for name, proc in procs.items():
            try:
                out, err = proc.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                out, err = proc.communicate()
            results[name] = (proc.returncode, out, err, REFUSALS[name][2])
    return results


@pytest.mark.parametrize('case', list(REFUSALS))
def test_bad_parameters_are_refused_with_one_line(refused, case):
    code, out, err, words = refused[case]
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1, err  # one line, no traceback, no rcl log
    for word in words:
        assert word in lines[0], lines[0]
    assert lines[0].split(':')[0] in ('plant', 'trajectory', 'controller', 'estimator')


class _Observer(Node):

    def __init__(self, context):
        super().__init__('observer', context=context)
        self.seen = set()
        for topic in (topics.DEPTH, topics.REF_DEPTH, topics.THRUST, topics.DISTURBANCE_ESTIMATE):
            self.create_subscription(msg_type(topic), topic,
                                     lambda msg, t=topic: self.seen.add(t), STREAM_QOS)


def test_params_file_with_overrides_is_accepted_and_sigint_exits_cleanly():
    # The four executables as `rov-depth sil` starts them: the default params file plus
    # `-p` overrides (an integer for a double, too), in separate processes on one domain.
    runs = {
        'plant': (['-p', 'mass:=60'], topics.DEPTH, 'mass', 60.0),
        'trajectory': (['-p', 'trajectory_period:=10.0'], topics.REF_DEPTH,
                       'trajectory_period', 10.0),
        'controller': (['-p', 'lambda:=2.0'], topics.THRUST, 'lambda', 2.0),
        'estimator': (['-p', 'estimator:=rbf_pinv'], topics.DISTURBANCE_ESTIMATE,
                      'estimator', 'rbf_pinv'),
    }
    with domain_coordinator.domain_id() as domain:
        procs = {exe: subprocess.Popen(
            [str(BIN / exe), '--ros-args', '--params-file', str(DEFAULT_YAML), *args],
            env=_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for exe, (args, _, _, _) in runs.items()}
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=domain)
        observer = _Observer(ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(observer)
        try:
            deadline = time.monotonic() + 30.0
            wanted = {topic for _, topic, _, _ in runs.values()}
            while observer.seen != wanted and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
            assert observer.seen == wanted, {e: p.poll() for e, p in procs.items()}
            for exe, (_, _, name, value) in runs.items():
                client = observer.create_client(GetParameters, f'/{exe}/get_parameters')
                assert client.wait_for_service(timeout_sec=10.0)
                future = client.call_async(GetParameters.Request(names=[name]))
                executor.spin_until_future_complete(future, timeout_sec=10.0)
                got = future.result().values[0]
                assert (got.string_value if isinstance(value, str) else got.double_value) \
                    == value, exe
        finally:
            executor.shutdown()
            observer.destroy_node()
            rclpy.try_shutdown(context=ctx)
            for proc in procs.values():
                if proc.poll() is None:
                    proc.send_signal(signal.SIGINT)
            results = {exe: proc.communicate(timeout=20) for exe, proc in procs.items()}
        for exe, proc in procs.items():
            assert proc.returncode == 0, (exe, results[exe][1])
            assert 'Traceback' not in results[exe][1]
