"""
A params file as ``ros2 run --ros-args --params-file`` takes it.

The scenario under ``/**`` (or any section: every node reads the same
scenario), the nodes' own parameters under ``/**`` or their node's section,
passed to the nodes in the run's params file; a name no node declares, or a
section for no node of the graph, is refused with one line.
"""

import pytest
from rov_depth_control.core import params, params_file
from rov_depth_control.sil.config import write_params_file
import yaml

FILE = """
/**:
  ros__parameters:
    mass: 60.0
    cpu_slice: 0.0002
/controller:
  ros__parameters:
    state_timeout: 0.2
estimator:
  ros__parameters:
    target_limit: 500.0
    lambda: 2.0
"""


def _write(tmp_path, text):
    path = tmp_path / 'p.yaml'
    path.write_text(text)
    return path


def test_scenario_and_node_parameters_are_split(tmp_path):
    scenario, nodes = params_file.split_params_file(_write(tmp_path, FILE))
    assert scenario == {'mass': 60.0, 'lambda': 2.0}
    assert nodes == {'/**': {'cpu_slice': 0.0002}, 'controller': {'state_timeout': 0.2},
                     'estimator': {'target_limit': 500.0}}
    loaded = params.load_scenario(_write(tmp_path, FILE))
    assert (loaded['mass'], loaded['lambda']) == (60.0, 2.0)


@pytest.mark.parametrize('text, message', [
    ('/controller:\n  ros__parameters:\n    thrust_timeout: 1.0\n',
     "unknown parameter 'thrust_timeout' for node 'controller' in section '/controller'"),
    ('/**:\n  ros__parameters:\n    cpu_slices: 1.0\n',
     "unknown parameter 'cpu_slices' for any node in section '/**'"),
    ('/pilot:\n  ros__parameters:\n    mass: 1.0\n',
     "params file section '/pilot' names no node of the graph"),
])
def test_a_name_no_node_declares_is_refused_naming_where(tmp_path, text, message):
    with pytest.raises(params.ParameterError) as err:
        params_file.split_params_file(_write(tmp_path, text))
    assert message in str(err.value) and '\n' not in str(err.value)


@pytest.mark.parametrize('key', ['controller', '/controller', '/rov/controller',
                                 '/**/controller'])
def test_a_node_section_is_matched_by_the_node_name(key):
    assert params_file.section_node(key) == 'controller'


def test_the_run_params_file_gives_each_node_its_own(tmp_path):
    scenario, nodes = params_file.split_params_file(_write(tmp_path, FILE))
    out = write_params_file(tmp_path / 'run.yaml', {'mass': 60.0}, nodes)
    doc = yaml.safe_load(out.read_text())
    assert doc == {'/**': {'ros__parameters': {'mass': 60.0, 'cpu_slice': 0.0002}},
                   'controller': {'ros__parameters': {'state_timeout': 0.2}},
                   'estimator': {'ros__parameters': {'target_limit': 500.0}}}
