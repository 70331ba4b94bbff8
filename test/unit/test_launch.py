"""
The launch file: the five nodes, the scenario file, the estimator argument, the middleware.

The nodes get the loopback-UDP Fast DDS profile of ``rov-depth sil`` unless
``loopback_udp:=false``; ``ros2 run`` users source the installed
``environment/loopback_udp.sh`` for the same two variables.
"""

import ast
import importlib.util
import os
from pathlib import Path
import re
import shutil
import subprocess
import sys
import types

import pytest

from rov_depth_control.sil import dds

ROOT = Path(__file__).resolve().parents[2]
LAUNCH = ROOT / 'launch' / 'depth_control.launch.py'
ENV_SCRIPT = ROOT / 'rov_depth_control' / 'data' / 'loopback_udp.sh'
NODE_NAMES = ['controller', 'estimator', 'plant', 'recorder', 'trajectory']


def _console_scripts():
    text = (ROOT / 'setup.py').read_text()
    return dict(re.findall(r"'([\w-]+) = rov_depth_control\.nodes\.(\w+):main'", text))


def _load_launch_module():
    spec = importlib.util.spec_from_file_location('depth_control_launch', LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_launch_file_names_the_five_node_executables_and_is_installed():
    # Runs everywhere (no launch import): the NODES tuple of the launch file are
    # console scripts of setup.py, and setup.py installs the launch file.
    tree = ast.parse(LAUNCH.read_text())
    nodes = next(ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign)
                 and getattr(n.targets[0], 'id', '') == 'NODES')
    assert set(nodes) == set(NODE_NAMES)
    assert set(nodes) <= set(_console_scripts())
    assert "glob('launch/*.launch.py')" in (ROOT / 'setup.py').read_text()


# --- The launch file against stand-ins of launch and launch_ros (runs everywhere) ----------

class _Recorded:
    """Stand-in of a launch class: keeps its constructor's arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def _stub_modules():
    """Return modules named like launch's, launch_ros's and ament_index_python's."""
    classes = {name: type(name, (_Recorded,), {}) for name in (
        'LaunchDescription', 'DeclareLaunchArgument', 'GroupAction', 'SetEnvironmentVariable',
        'IfCondition', 'LaunchConfiguration', 'PythonExpression', 'Node')}
    where = {'launch': ['LaunchDescription'],
             'launch.actions': ['DeclareLaunchArgument', 'GroupAction', 'SetEnvironmentVariable'],
             'launch.conditions': ['IfCondition'],
             'launch.substitutions': ['LaunchConfiguration', 'PythonExpression'],
             'launch_ros': [], 'launch_ros.actions': ['Node']}
    modules = {}
    for module_name, names in where.items():
        modules[module_name] = types.ModuleType(module_name)
        for name in names:
            setattr(modules[module_name], name, classes[name])
    packages = types.ModuleType('ament_index_python.packages')
    packages.get_package_share_directory = lambda package: f'/prefix/share/{package}'
    modules['ament_index_python.packages'] = packages
    return modules, classes


@pytest.fixture
def stubbed_description(monkeypatch):
    modules, classes = _stub_modules()
    for name, module in modules.items():
        monkeypatch.setitem(sys.modules, name, module)
    return _load_launch_module().generate_launch_description(), classes


def test_the_nodes_get_the_loopback_profile_in_a_scoped_group(stubbed_description):
    desc, c = stubbed_description
    (entities,) = desc.args
    args = {a.args[0]: a.kwargs for a in entities if isinstance(a, c['DeclareLaunchArgument'])}
    assert args['loopback_udp']['default_value'] == 'true'
    assert 'across machines' in args['loopback_udp']['description']
    (group,) = [e for e in entities if isinstance(e, c['GroupAction'])]
    # Scoped: the variables apply to the group's nodes only, not to an including launch.
    assert group.kwargs.get('scoped', True) is True
    actions = group.args[0]
    sets = [a for a in actions if isinstance(a, c['SetEnvironmentVariable'])]
    nodes = [a for a in actions if isinstance(a, c['Node'])]
    assert sorted(n.kwargs['executable'] for n in nodes) == sorted(NODE_NAMES + ['live'])
    # The live node only with live:=true (the Foxglove WebSocket server).
    (live,) = [n for n in nodes if n.kwargs['executable'] == 'live']
    assert live.kwargs['condition'].args[0].args == ('live',)
    assert args['live']['default_value'] == 'false'
    assert args['live_host']['default_value'] == '127.0.0.1'
    # Every variable is set before the first node starts (launch runs the group in order).
    assert max(actions.index(s) for s in sets) < min(actions.index(n) for n in nodes)
    # dds.py's variables, under the opt-out argument.
    assert dict(s.args for s in sets) == dds.loopback_environment()
    for s in sets:
        condition = s.kwargs['condition']
        assert isinstance(condition, c['IfCondition'])
        assert condition.args[0].args == ('loopback_udp',)


def test_the_loopback_environment_names_the_package_profile():
    env = dds.loopback_environment()
    assert set(env) == {dds.PROFILE_ENV[0], dds.DISCOVERY_ENV}
    assert Path(env[dds.PROFILE_ENV[0]]).read_text() == dds.FASTDDS_PROFILE
    # SUBNET: LOCALHOST would make rmw_fastrtps add the shared memory the profile leaves out.
    assert env[dds.DISCOVERY_ENV] == 'SUBNET'
    # `rov-depth sil` started from this environment keeps the profile and the range.
    assert dds.discovery_range(env) == 'SUBNET'
    children = dds.child_env(7, 'm', base=env)
    assert children[dds.PROFILE_ENV[0]] == env[dds.PROFILE_ENV[0]]
    assert children[dds.DISCOVERY_ENV] == 'SUBNET'


@pytest.mark.parametrize('path, expected', [
    ('/opt/ros/jazzy/share/rov_depth_control/environment/fastdds_loopback_udp.xml', 'SUBNET'),
    ('/tmp/run/logs/' + dds.OWN_PROFILE_NAME, 'SUBNET'),
    ('/their/own.xml', 'LOCALHOST'),
    ('/their/not_fastdds_loopback_udp.xml', 'LOCALHOST'),
])
def test_discovery_range_recognises_our_profile_by_its_file_name(path, expected):
    assert dds.discovery_range({dds.PROFILE_ENV[0]: path}) == expected


# --- The script `ros2 run` users source -------------------------------------------------------

def _source(shell, script, cwd):
    """Return (variables, stderr, rc) of ``shell`` after sourcing ``script`` from ``cwd``."""
    env = {k: v for k, v in os.environ.items()
           if k not in dds.PROFILE_ENV + (dds.DISCOVERY_ENV,)}
    command = f'. {script} && echo "P=${dds.PROFILE_ENV[0]}" && echo "R=${dds.DISCOVERY_ENV}"'
    r = subprocess.run([shell, '-c', command], capture_output=True, text=True, timeout=30,
                       env=env, cwd=cwd)
    values = dict(line.split('=', 1) for line in r.stdout.splitlines() if '=' in line)
    return values, r.stderr, r.returncode


def test_setup_installs_the_script_next_to_the_profile():
    text = (ROOT / 'setup.py').read_text()
    assert "'share/' + package_name + '/environment'" in text
    for path in (ENV_SCRIPT, dds.PROFILE_PATH):
        assert f"'{path.relative_to(ROOT)}'" in text


@pytest.mark.parametrize('relative', [True, False])
def test_sourcing_the_script_in_bash_sets_the_loopback_environment(tmp_path, relative):
    # Sourced by a relative path from elsewhere too: the script finds the profile
    # from its own location, not from the working directory.
    script = os.path.relpath(ENV_SCRIPT, tmp_path) if relative else str(ENV_SCRIPT)
    values, stderr, rc = _source('bash', script, tmp_path)
    assert rc == 0 and stderr == ''
    expected = dds.loopback_environment()
    assert Path(values['P']).is_absolute()
    assert Path(values['P']).resolve() == Path(expected[dds.PROFILE_ENV[0]]).resolve()
    assert values['R'] == expected[dds.DISCOVERY_ENV]


def test_the_script_without_its_profile_sets_nothing_and_says_why(tmp_path):
    shutil.copy(ENV_SCRIPT, tmp_path)
    values, stderr, rc = _source('bash', tmp_path / ENV_SCRIPT.name, tmp_path)
    assert rc == 0, "a sourced script must not end the user's shell"
    assert values == {'P': '', 'R': ''}
    assert len(stderr.splitlines()) == 1 and 'fastdds_loopback_udp.xml' in stderr


def test_the_script_in_a_shell_that_cannot_locate_it_says_so():
    dash = shutil.which('dash')
    if dash is None:
        pytest.skip('dash is not installed')
    values, stderr, rc = _source(dash, ENV_SCRIPT, ROOT)
    assert rc == 0 and values == {'P': '', 'R': ''}
    assert len(stderr.splitlines()) == 1 and 'bash or zsh' in stderr


# --- The real launch description (where launch_ros is installed) -----------------------------

def test_launch_description_with_launch_ros():
    pytest.importorskip('launch_ros', reason='launch_ros is not installed here (it comes with '
                                             'a full ROS 2 installation, not from PyPI)')
    from launch import LaunchContext
    from launch.actions import DeclareLaunchArgument, GroupAction, SetEnvironmentVariable
    from launch.utilities import perform_substitutions
    from launch_ros.actions import Node
    module = _load_launch_module()
    try:
        desc = module.generate_launch_description()
    except Exception as exc:  # the package is not installed in an ament prefix
        pytest.skip(f'rov_depth_control is not installed where ament finds it: {exc}')
    args = {a.name: a for a in desc.entities if isinstance(a, DeclareLaunchArgument)}
    assert {'estimator', 'params_file', 'bag_path', 'use_plant', 'loopback_udp'} <= set(args)
    assert args['params_file'].default_value[0].perform(LaunchContext()).endswith(
        'config/default.yaml')
    (group,) = [e for e in desc.entities if isinstance(e, GroupAction)]
    actions = group.get_sub_entities()
    nodes = [e for e in actions if isinstance(e, Node)]
    assert sorted(n.node_executable for n in nodes) == sorted(NODE_NAMES + ['live'])
    for value, expected in (('true', dds.loopback_environment()), ('false', {})):
        context = LaunchContext()
        context.launch_configurations['loopback_udp'] = value
        applied = {perform_substitutions(context, a.name): perform_substitutions(context, a.value)
                   for a in actions if isinstance(a, SetEnvironmentVariable)
                   and a.condition.evaluate(context)}
        assert applied == expected, value
