"""`ros2 launch particle_sim particle_sim.launch.py [params_file:=FILE] [rviz:=true]`

The particle_sim node on a scenario file (default: the installed BV reference case,
msg_configs/bv_reference.yaml) and, with `rviz:=true`, RViz 2 on the shipped config
(rviz/particle_sim.rviz: fixed frame `chamber`, the particle cloud coloured by diameter, the
markers, and the "Publish Point" tool on /clicked_point to inject where you click). A
`params_file` that does not exist is refused before anything starts (the node would otherwise
run on its built-in defaults, which are not the reference scenario).

Keep DDS on this machine unless you mean otherwise: export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription

PACKAGE = 'particle_sim'


def node_on_params_file(context):
    """The node, if `params_file` names a file; otherwise the launch fails, saying so."""
    params_file = LaunchConfiguration('params_file').perform(context)
    if not os.path.isfile(params_file):
        raise FileNotFoundError(f'params_file:={params_file}: no such file (give a node '
                                'parameter file, e.g. msg_configs/bv_reference.yaml)')
    return [Node(package=PACKAGE, executable='particle_sim_node', name='particle_sim',
                 parameters=[params_file], output='screen')]


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory(PACKAGE)
    return LaunchDescription([
        DeclareLaunchArgument(
            'params_file', default_value=os.path.join(share, 'msg_configs', 'bv_reference.yaml'),
            description='node parameter file (msg_configs/*.yaml)'),
        DeclareLaunchArgument('rviz', default_value='false',
                              description='also start RViz 2 with rviz/particle_sim.rviz'),
        OpaqueFunction(function=node_on_params_file),
        Node(package='rviz2', executable='rviz2', name='rviz2', output='screen',
             arguments=['-d', os.path.join(share, 'rviz', 'particle_sim.rviz')],
             condition=IfCondition(LaunchConfiguration('rviz'))),
    ])
