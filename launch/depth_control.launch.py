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
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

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
                                          'rbf_pinv, exact_model, disturbance_observer'),
        DeclareLaunchArgument('law', default_value='feedback_linearization',
                              description='control law: feedback_linearization, pid, '
                                          'sliding_mode'),
        DeclareLaunchArgument('bag_path', default_value='rov_depth_bag',
                              description="directory of the recorder's MCAP bag (must not exist)"),
        DeclareLaunchArgument('use_plant', default_value='true',
                              description="false: a real vehicle publishes the plant's topics"),
    ]
    # The estimator kind and the law are part of the scenario: every node gets the same.
    scenario = [params_file, {'estimator': LaunchConfiguration('estimator'),
                              'law': LaunchConfiguration('law')}]
    own = {'recorder': [{'bag_path': LaunchConfiguration('bag_path')}]}
    nodes = [
        Node(package=PACKAGE, executable=name, name=name, output='screen',
             parameters=scenario + own.get(name, []),
             condition=IfCondition(LaunchConfiguration('use_plant')) if name == 'plant' else None)
        for name in NODES
    ]
    return LaunchDescription(arguments + nodes)
