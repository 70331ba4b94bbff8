"""
The package as a ROS 2 user gets it: `colcon build`, then the executables `ros2 run` finds.

ros2cli is not installable here; `ros2 run PKG EXE` runs <prefix>/lib/PKG/EXE of the
package's ament prefix, so that is what the test runs after sourcing setup.bash.
"""

import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

from rov_depth_control.live import LAYOUT_PATH

ROOT = Path(__file__).resolve().parents[2]
COLCON = Path(sys.executable).with_name('colcon')


@pytest.fixture(scope='module')
def install(tmp_path_factory):
    if not COLCON.exists():
        pytest.skip('colcon is not installed in this environment')
    ws = tmp_path_factory.mktemp('ws')
    env = dict(os.environ, AMENT_PREFIX_PATH=os.environ.get('AMENT_PREFIX_PATH', sys.prefix))
    r = subprocess.run([str(COLCON), 'build', '--base-paths', str(ROOT), '--build-base',
                        str(ws / 'build'), '--install-base', str(ws / 'install')],
                       cwd=ws, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    return ws / 'install'


def sourced(install, command, timeout=60):
    """Run ``command`` in bash after ``source install/setup.bash``, as a user would."""
    script = f'source {install}/setup.bash && {command}'
    env = {k: v for k, v in os.environ.items() if k != 'PYTHONPATH'}
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return subprocess.run(['bash', '-c', script], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=install.parent)


def test_install_layout(install):
    prefix = install / 'rov_depth_control'
    for exe in ('plant', 'trajectory', 'controller', 'estimator', 'recorder', 'live',
                'rov-depth'):
        assert os.access(prefix / 'lib' / 'rov_depth_control' / exe, os.X_OK), exe
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' /
            'rov_depth_control').exists()
    assert (prefix / 'share' / 'rov_depth_control' / 'package.xml').exists()
    assert (prefix / 'share' / 'rov_depth_control' / 'config' / 'default.yaml').exists()
    for name in ('loopback_udp.sh', 'fastdds_loopback_udp.xml'):
        assert (prefix / 'share' / 'rov_depth_control' / 'environment' / name).exists(), name
    layout = prefix / 'share' / 'rov_depth_control' / 'layouts' / 'foxglove_layout.json'
    assert layout.read_text() == LAYOUT_PATH.read_text()


def test_sourced_environment_script_gives_the_loopback_profile(install):
    # What the README has `ros2 run` users source; `ros2 pkg prefix --share` is
    # the ament index's share directory, as get_package_share_directory finds it.
    share = install / 'rov_depth_control' / 'share' / 'rov_depth_control'
    find_share = (f'{sys.executable} -c "from ament_index_python.packages import '
                  'get_package_share_directory as s; print(s(\'rov_depth_control\'))"')
    r = sourced(install, f'source "$({find_share})/environment/loopback_udp.sh" && '
                         'echo "$FASTRTPS_DEFAULT_PROFILES_FILE" && '
                         'echo "$ROS_AUTOMATIC_DISCOVERY_RANGE" && '
                         f'{sys.executable} -c "from rov_depth_control.sil import dds; '
                         'print(dds.discovery_range()); print(dds.PROFILE_PATH)"')
    assert r.returncode == 0 and r.stderr == '', r.stderr
    profile, discovery, sil_range, launch_profile = r.stdout.split()
    assert profile == str(share / 'environment' / 'fastdds_loopback_udp.xml')
    assert discovery == 'SUBNET'
    # `rov-depth sil` keeps both; the launch file's profile (the installed python
    # package's copy) is the same file.
    assert sil_range == 'SUBNET'
    assert Path(launch_profile).is_relative_to(install)
    assert Path(launch_profile).read_text() == Path(profile).read_text()


def test_sourced_package_is_found_on_the_ament_prefix(install):
    r = sourced(install, f'{sys.executable} -c "from ament_index_python.packages import '
                         'get_package_prefix as p; print(p(\'rov_depth_control\'))"')
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == str(install / 'rov_depth_control')


def test_installed_executables_read_ros_args(install):
    # What `ros2 run rov_depth_control plant --ros-args -p mass:=-1.0` runs: refused, one line.
    exe = install / 'rov_depth_control' / 'lib' / 'rov_depth_control' / 'plant'
    r = sourced(install, f'{exe} --ros-args -p mass:=-1.0')
    assert r.returncode != 0 and 'mass' in r.stderr and 'Traceback' not in r.stderr


def test_installed_cli_finds_its_default_scenario(install, tmp_path):
    exe = install / 'rov_depth_control' / 'lib' / 'rov_depth_control' / 'rov-depth'
    r = sourced(install, f'{exe} simulate --out {tmp_path} --estimators none --duration 1')
    assert r.returncode == 0, r.stderr
    assert (tmp_path / 'table1.json').exists()
    shutil.rmtree(tmp_path)
