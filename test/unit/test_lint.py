"""
The checks a ROS 2 Python package runs: ament_flake8 and ament_pep257.

The same tools, configuration and conventions as ``colcon test`` in an
ament_python package (flake8 with ROS 2's plugins and ``ament_flake8.ini``;
pydocstyle with the "ament" convention), over the package, its tests,
scripts, launch file and setup.py.
"""

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# examples/: the packages' sources and tests (not a build/ an install there leaves)
PATHS = ['rov_depth_control', 'test', 'scripts', 'launch', 'setup.py',
         'examples/rov_lowpass_observer/rov_lowpass_observer',
         'examples/rov_lowpass_observer/test']


@pytest.fixture
def in_root():
    here = os.getcwd()
    os.chdir(ROOT)
    yield
    os.chdir(here)


@pytest.mark.linter
def test_flake8(in_root):
    main = pytest.importorskip('ament_flake8.main', reason='ament_flake8 is not installed')
    rc, errors = main.main_with_errors(argv=PATHS)
    assert rc == 0, f'{len(errors)} flake8 errors:\n' + '\n'.join(errors[:50])


@pytest.mark.linter
def test_pep257(in_root):
    main = pytest.importorskip('ament_pep257.main', reason='ament_pep257 is not installed')
    assert main.main(argv=PATHS) == 0, 'pep257 errors (listed above)'
