# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Launch the dynamic microphone array: mic_localizer + source_localizer, optionally the simulator and rviz2.

For users with a full ROS 2 installation (launch, launch_ros)::

    ros2 launch dynarray_ros dynarray.launch.py                      # nodes only (a real robot)
    ros2 launch dynarray_ros dynarray.launch.py simulate:=true rviz:=true
    ros2 launch dynarray_ros dynarray.launch.py namespace:=robot1 array_file:=/path/array.yaml

On a robot the audio comes from ``audio_capture`` (started here with ``capture:=true``), images from the
camera driver (remap its topics onto ``image_raw`` / ``camera_info``) and ``odom`` from the base.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, GroupAction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    """Return the nodes of the dynamic microphone array, with their launch arguments."""
    share = FindPackageShare('dynarray_ros')
    args = [
        DeclareLaunchArgument('array_file',
                              default_value=PathJoinSubstitution([share, 'config', 'array.yaml']),
                              description='array description file (microphones, camera mount, grid)'),
        DeclareLaunchArgument('scenario_file',
                              default_value=PathJoinSubstitution([share, 'config', 'scenario_default.yaml']),
                              description='simulated scene (only with simulate:=true)'),
        DeclareLaunchArgument('namespace', default_value='', description='namespace of every node'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='follow /clock (with simulate:=true the simulator publishes it)'),
        DeclareLaunchArgument('simulate', default_value='false', description='start the simulated robot'),
        DeclareLaunchArgument('rate_factor', default_value='1.0', description='simulator speed-up'),
        DeclareLaunchArgument('capture', default_value='false', description='start audio_capture'),
        DeclareLaunchArgument('max_image_lag', default_value='0.0',
                              description='mic_localizer: skip images that waited longer than this (s; '
                                          '0 processes every image, as replays need; a live robot: 1.0)'),
        DeclareLaunchArgument('rviz', default_value='false',
                              description='start rviz2 with config/dynarray.rviz'),
    ]
    array_file = LaunchConfiguration('array_file')
    use_sim_time = LaunchConfiguration('use_sim_time')
    common = {'array_file': array_file, 'use_sim_time': use_sim_time}
    ns = LaunchConfiguration('namespace')
    nodes = GroupAction([
        Node(namespace=ns, package='dynarray_ros', executable='mic_localizer', name='mic_localizer',
             output='screen', parameters=[common, {'max_image_lag': LaunchConfiguration('max_image_lag')}]),
        Node(namespace=ns, package='dynarray_ros', executable='source_localizer', name='source_localizer',
             output='screen', parameters=[common]),
        Node(namespace=ns, package='dynarray_ros', executable='audio_capture', name='audio_capture',
             output='screen', parameters=[common],
             condition=IfCondition(LaunchConfiguration('capture'))),
        Node(namespace=ns, package='dynarray_ros', executable='simulator', name='simulator', output='screen',
             parameters=[{'array_file': array_file,
                          'scenario_file': LaunchConfiguration('scenario_file'),
                          'rate_factor': LaunchConfiguration('rate_factor'),
                          'publish_clock': use_sim_time}],
             condition=IfCondition(LaunchConfiguration('simulate'))),
        Node(namespace=ns, package='rviz2', executable='rviz2', name='rviz2', output='log',
             arguments=['-d', PathJoinSubstitution([share, 'config', 'dynarray.rviz'])],
             parameters=[{'use_sim_time': use_sim_time}],
             condition=IfCondition(LaunchConfiguration('rviz'))),
    ])
    return LaunchDescription(args + [nodes])
