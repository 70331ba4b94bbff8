"""
The table of the nodes' own parameters (core/params.py) is what the nodes declare.

``rov-depth sil --params-file`` and ``rov-depth simulate --params-file`` check
a file's names against that table without starting ROS; here each node is
built in-process, in real time and in lockstep, and what it declared is
compared with the table and the scenario's names.
"""

from node_harness import graph
import pytest
from rov_depth_control import graph as spec
from rov_depth_control.core import params, params_file
from rov_depth_control.nodes.controller import ControllerNode
from rov_depth_control.nodes.estimator import EstimatorNode
from rov_depth_control.nodes.plant import PlantNode
from rov_depth_control.nodes.recorder import Recorder
from rov_depth_control.nodes.trajectory import TrajectoryNode

NODES = {'plant': PlantNode, 'trajectory': TrajectoryNode, 'controller': ControllerNode,
         'estimator': EstimatorNode, 'recorder': Recorder}
# Declared by rclpy itself, or by the harness (not parameters of ours); rclpy's topics.
RCLPY = {'use_sim_time', 'start_type_description_service'}
RCLPY_TOPICS = {'/rosout', '/parameter_events'}


def _declared(name, tmp_path, lockstep):
    extra = {'bag_path': str(tmp_path / f'bag_{lockstep}')} if name == 'recorder' else {}
    if name != 'recorder':
        extra['lockstep'] = lockstep
    with graph() as g:
        node = g.add(NODES[name], **extra)
        return (set(node.list_parameters([], 0).names) - RCLPY,
                {s.topic_name for s in node.subscriptions} - RCLPY_TOPICS,
                {p.topic_name for p in node.publishers} - RCLPY_TOPICS)


@pytest.mark.parametrize('name', sorted(NODES))
def test_each_node_declares_its_table_entry_and_scenario_names(name, tmp_path):
    real_time, lockstep = _declared(name, tmp_path, False), _declared(name, tmp_path, True)
    own = (real_time[0] | lockstep[0]) - set(params.SPECS)
    assert own == params_file.NODE_PARAMETERS[name]
    # ... and has the subscriptions and publications of graph.py (default parameters).
    for mode, (_, subscribed, published) in ((spec.REAL_TIME, real_time),
                                             (spec.LOCKSTEP, lockstep)):
        assert subscribed == set(spec.subscriptions(name, mode)), mode
        assert published == set(spec.publications(name, mode)), mode


def test_the_run_params_file_reaches_each_node(tmp_path):
    # What rov-depth sil writes from a user's file: ROS routes '/**' to every node
    # and a node's own section to that node only.
    import domain_coordinator
    import rclpy

    from rov_depth_control.sil.config import write_params_file
    user = tmp_path / 'user.yaml'
    user.write_text('/**:\n  ros__parameters:\n    cpu_slice: 0.0002\n'
                    '/controller:\n  ros__parameters:\n    state_timeout: 0.2\n')
    scenario, own = params_file.split_params_file(user)
    run = write_params_file(tmp_path / 'run.yaml', params.load_scenario(user), own)
    with domain_coordinator.domain_id() as domain:
        ctx = rclpy.Context()
        rclpy.init(args=['--ros-args', '--params-file', str(run)], context=ctx,
                   domain_id=domain)
        try:
            ctl = ControllerNode(context=ctx, start_parameter_services=False)
            plant = PlantNode(context=ctx, start_parameter_services=False)
            est = EstimatorNode(context=ctx, start_parameter_services=False)
            assert ctl.get_parameter('state_timeout').value == 0.2
            assert ctl.get_parameter('cpu_slice').value == 0.0002
            assert plant.get_parameter('cpu_slice').value == 0.0002
            assert est.get_parameter('state_timeout').value == 0.1  # the controller's only
            for node in (ctl, plant, est):
                node.destroy_node()
        finally:
            rclpy.try_shutdown(context=ctx)
