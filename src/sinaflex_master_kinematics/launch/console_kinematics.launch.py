"""
Launch the Sinaflex kinematics node, robot_state_publisher (and optionally the simulator).

    ros2 launch sinaflex_master_kinematics console_kinematics.launch.py
    ros2 launch sinaflex_master_kinematics console_kinematics.launch.py simulator:=true
    ros2 launch sinaflex_master_kinematics console_kinematics.launch.py \
        params_file:=/path/params.yaml geometry_file:=/path/geometry.yaml
    ros2 launch sinaflex_master_kinematics console_kinematics.launch.py \
        joint_states_topic:=urdf/joint_states     # with input_topics: joint_states

robot_state_publisher gets the console's URDF generated from the same geometry file as the
node (core.urdf.console_urdf), and turns the node's joint_states (URDF joint names) into TF
for both handles (docs/viewers.md).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def _robot_state_publisher(context):
    # Imported here: the launch file is read by tools that need no kinematics package.
    from sinaflex_master_kinematics.core.geometry import load_geometry
    from sinaflex_master_kinematics.core.urdf import console_urdf
    geometry = load_geometry(LaunchConfiguration('geometry_file').perform(context) or None)
    urdf = console_urdf(geometry, geometry.handles)
    return [Node(package='robot_state_publisher', executable='robot_state_publisher',
                 name='robot_state_publisher', output='screen',
                 parameters=[{'robot_description': ParameterValue(urdf, value_type=str)}],
                 remappings=[('joint_states', LaunchConfiguration('joint_states_topic'))],
                 condition=IfCondition(LaunchConfiguration('robot_state_publisher')))]


def generate_launch_description():
    share = get_package_share_directory('sinaflex_master_kinematics')
    return LaunchDescription([
        DeclareLaunchArgument('params_file',
                              default_value=os.path.join(share, 'config',
                                                         'kinematics_node.yaml'),
                              description='kinematics_node parameters'),
        DeclareLaunchArgument('geometry_file', default_value='',
                              description='geometry YAML (empty = installed default)'),
        DeclareLaunchArgument('simulator', default_value='false',
                              description='also start console_simulator'),
        DeclareLaunchArgument('simulator_rate_hz', default_value='1000.0'),
        DeclareLaunchArgument('robot_state_publisher', default_value='true',
                              description='start robot_state_publisher (TF of both handles)'),
        DeclareLaunchArgument('joint_states_topic', default_value='joint_states',
                              description="the node's URDF joint states (urdf/joint_states "
                                          'when the node reads the drivers on joint_states)'),
        Node(package='sinaflex_master_kinematics', executable='kinematics_node',
             name='sinaflex_kinematics', output='screen',
             parameters=[LaunchConfiguration('params_file'),
                         {'geometry_file': LaunchConfiguration('geometry_file')}]),
        OpaqueFunction(function=_robot_state_publisher),
        Node(package='sinaflex_master_kinematics', executable='console_simulator',
             name='sinaflex_console_simulator', output='screen',
             parameters=[{'rate_hz': LaunchConfiguration('simulator_rate_hz'),
                          'geometry_file': LaunchConfiguration('geometry_file')}],
             condition=IfCondition(LaunchConfiguration('simulator'))),
    ])
