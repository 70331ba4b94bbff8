"""
The paper's experiment on the node graph: plant, trajectory, controller, estimator, recorder.

``ros2 launch rov_depth_control depth_control.launch.py estimator:=rbf_pinv``

Every node reads the scenario from ``params_file`` (default: the installed
config/default.yaml, the paper's values; a scenario of config/scenarios/ goes
over it); ``estimator`` picks the disturbance estimator (none, perceptron,
rbf_gd, rbf_pinv, exact_model, disturbance_observer: the registry refuses
other names), ``law`` the controller's law (feedback_linearization, pid,
sliding_mode) and ``bag_path`` where the recorder writes its bag. Replace the
simulated plant by a real vehicle by leaving out ``plant`` (``use_plant:=false``)
and remapping the vehicle's topics to /rov/depth, /rov/velocity and /rov/thrust.

The nodes run on the loopback-UDP Fast DDS profile of ``rov-depth sil`` (no
shared memory, discovery on 127.0.0.1; docs/design.md, "Middleware"): the launch
sets FASTRTPS_DEFAULT_PROFILES_FILE and ROS_AUTOMATIC_DISCOVERY_RANGE for its
own nodes only. ``loopback_udp:=false`` leaves both as the environment has them:
one's own middleware configuration, e.g. for a graph across machines.

``live:=true`` also starts the live node: the graph's topics for the Foxglove app on
``ws://live_host:live_port`` (default ws://127.0.0.1:8765, this machine only).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, GroupAction, SetEnvironmentVariable
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from rov_depth_control import graph
from rov_depth_control.sil.dds import loopback_environment

PACKAGE = 'rov_depth_control'
NODES = ('plant', 'trajectory', 'controller', 'estimator', 'recorder')


def generate_launch_description():
    default_params = os.path.join(get_package_share_directory(PACKAGE), 'config', 'default.yaml')
    params_file = LaunchConfiguration('params_file')
    arguments = [
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='ROS 2 params file of the scenario (/** section)'),
        DeclareLaunchArgument('estimator', default_value='perceptron',
                              description='disturbance estimator: none, perceptron, rbf_gd, '
                                          'rbf_pinv, exact_model, disturbance_observer, indi'),
        DeclareLaunchArgument('law', default_value='feedback_linearization',
                              description='control law: feedback_linearization, pid, '
                                          'sliding_mode, ardusub'),
        DeclareLaunchArgument('bag_path', default_value='rov_depth_bag',
                              description="directory of the recorder's MCAP bag (must not exist)"),
        DeclareLaunchArgument('use_plant', default_value='true',
                              description="false: a real vehicle publishes the plant's topics"),
        DeclareLaunchArgument('loopback_udp', default_value='true',
                              description='true: the nodes use the loopback-UDP Fast DDS '
                                          'profile (one machine, no shared memory); false: '
                                          'they keep the middleware configuration of the '
                                          'environment (e.g. across machines)'),
        DeclareLaunchArgument('live', default_value='false',
                              description='true: the live node serves the topics over the '
                                          'Foxglove WebSocket protocol'),
        DeclareLaunchArgument('live_host', default_value='127.0.0.1',
                              description="the live node's address (0.0.0.0: every interface)"),
        DeclareLaunchArgument('live_port', default_value='8765',
                              description="the live node's TCP port"),
    ]
    # The estimator kind and the law are part of the scenario: every node gets the same.
    scenario = [params_file, {'estimator': LaunchConfiguration('estimator'),
                              'law': LaunchConfiguration('law')}]
    # t = 0 once every node that subscribes to the reference hears it and the simulated
    # plant (and the recorder) hear the experiment's start: the world starts with it. The
    # counts are the graph's (rov_depth_control/graph.py), with the plant or without, and
    # one more with the live node (it subscribes to every topic).
    waits = {}
    for param in graph.NODES['trajectory'].waits:
        with_plant = graph.subscriber_wait('trajectory', param, NODES)
        without = graph.subscriber_wait('trajectory', param, [n for n in NODES if n != 'plant'])
        waits[param] = PythonExpression([
            f"({with_plant} if '", LaunchConfiguration('use_plant'), f"' == 'true' else "
            f"{without}) + ('", LaunchConfiguration('live'), "' == 'true')"])
    own = {'recorder': [{'bag_path': LaunchConfiguration('bag_path')}],
           'trajectory': [waits]}
    nodes = [
        Node(package=PACKAGE, executable=name, name=name, output='screen',
             parameters=scenario + own.get(name, []),
             condition=IfCondition(LaunchConfiguration('use_plant')) if name == 'plant' else None)
        for name in NODES
    ]
    nodes.append(Node(package=PACKAGE, executable='live', name='live', output='screen',
                      parameters=[{'host': LaunchConfiguration('live_host'),
                                   'port': LaunchConfiguration('live_port')}],
                      condition=IfCondition(LaunchConfiguration('live'))))
    # The variables of `rov-depth sil`'s children (sil/dds.py), for this group's
    # nodes only: scoped, they do not reach a launch file that includes this one.
    loopback = IfCondition(LaunchConfiguration('loopback_udp'))
    middleware = [SetEnvironmentVariable(name, value, condition=loopback)
                  for name, value in loopback_environment().items()]
    return LaunchDescription(arguments + [GroupAction(middleware + nodes, scoped=True)])
