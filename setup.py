from glob import glob

from setuptools import find_packages, setup

package_name = 'rov_depth_control'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/config/scenarios', glob('config/scenarios/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        # `source .../environment/loopback_udp.sh`: the profile next to the script.
        ('share/' + package_name + '/environment',
         ['rov_depth_control/data/loopback_udp.sh',
          'rov_depth_control/data/fastdds_loopback_udp.xml']),
        # Foxglove's layout of Figure 3 (README, "Watching a run").
        ('share/' + package_name + '/layouts', ['rov_depth_control/data/foxglove_layout.json']),
    ],
    package_data={package_name: ['data/*.yaml', 'data/*.xml', 'data/*.json']},
    scripts=['scripts/rov_depth_sil'],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='rov_depth_control maintainers',
    maintainer_email='maintainers@rov-depth-control.invalid',
    description='FL depth control of a ROV with online neural disturbance estimators '
                '(ROS 2 Jazzy SIL).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant = rov_depth_control.nodes.plant:main',
            'trajectory = rov_depth_control.nodes.trajectory:main',
            'controller = rov_depth_control.nodes.controller:main',
            'estimator = rov_depth_control.nodes.estimator:main',
            'recorder = rov_depth_control.nodes.recorder:main',
            'live = rov_depth_control.nodes.live:main',
            'rov-depth = rov_depth_control.cli:main',
        ],
    },
)
