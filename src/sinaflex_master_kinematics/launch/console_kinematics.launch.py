"""Launch the Sinaflex kinematics node (and optionally the console simulator).

    ros2 launch sinaflex_master_kinematics console_kinematics.launch.py
    ros2 launch sinaflex_master_kinematics console_kinematics.launch.py simulator:=true
    ros2 launch sinaflex_master_kinematics console_kinematics.launch.py \
        params_file:=/path/params.yaml geometry_file:=/path/geometry.yaml
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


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
        Node(package='sinaflex_master_kinematics', executable='kinematics_node',
             name='sinaflex_kinematics', output='screen',
             parameters=[LaunchConfiguration('params_file'),
                         {'geometry_file': LaunchConfiguration('geometry_file')}]),
        Node(package='sinaflex_master_kinematics', executable='console_simulator',
             name='sinaflex_console_simulator', output='screen',
             parameters=[{'rate_hz': LaunchConfiguration('simulator_rate_hz'),
                          'geometry_file': LaunchConfiguration('geometry_file')}],
             condition=IfCondition(LaunchConfiguration('simulator'))),
    ])
