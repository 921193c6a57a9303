# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Launch the dynamic microphone array on a live robot, a bag replay or the simulator (optionally rviz2).

For users with a full ROS 2 installation (launch, launch_ros)::

    ros2 launch dynarray_ros dynarray.launch.py capture:=true device:=USB image_raw_topic:=/camera/image_raw
    ros2 launch dynarray_ros dynarray.launch.py use_sim_time:=true params_file:=<share>/config/replay.yaml
    ros2 launch dynarray_ros dynarray.launch.py simulate:=true rviz:=true

(``<share>``: ``$(ros2 pkg prefix dynarray_ros)/share/dynarray_ros``; the second is a bag replay.)

``params_file`` (default: the installed ``config/live.yaml``) is given to every node of this package but
the simulator; ``array_file``, ``use_sim_time`` and ``device`` are set after it and win. The ``*_topic``
arguments remap the five topics the nodes share onto the robot's (every node gets every remap; a node
that does not use a topic ignores it).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, GroupAction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

#: the topics the nodes share, each remapped by the launch argument ``<topic>_topic``
REMAPPED_TOPICS = ('audio', 'image_raw', 'camera_info', 'odom', 'cmd_vel')
#: the nodes of this package a run may start: launch argument, executable, started by default
PACKAGE_NODES = (
    ('capture', 'audio_capture', 'false'),
    ('mic_localizer', 'mic_localizer', 'true'),
    ('source_localizer', 'source_localizer', 'true'),
    ('discovery', 'mic_discovery', 'false'),
)


def _arguments(share):
    """Return the launch arguments, with defaults and descriptions."""
    config = [share, 'config']
    args = [
        DeclareLaunchArgument('namespace', default_value='', description='namespace of every node'),
        DeclareLaunchArgument('params_file', default_value=PathJoinSubstitution(config + ['live.yaml']),
                              description='ROS parameters file of the nodes (config/live.yaml for a robot, '
                                          'config/replay.yaml for a bag replay)'),
        DeclareLaunchArgument('array_file', default_value=PathJoinSubstitution(config + ['array.yaml']),
                              description='array description file (microphones, camera mount, grid)'),
        DeclareLaunchArgument('device', default_value='',
                              description='audio_capture: PortAudio input device, index or name substring '
                                          '(empty: the default input)'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='follow /clock (a bag played with --clock, or simulate:=true)'),
        DeclareLaunchArgument('scenario_file', default_value=PathJoinSubstitution(
            config + ['scenario_default.yaml']), description='simulated scene (only with simulate:=true)'),
        DeclareLaunchArgument('simulate', default_value='false', description='start the simulated robot'),
        DeclareLaunchArgument('rate_factor', default_value='1.0', description='simulator speed-up'),
        DeclareLaunchArgument('rviz', default_value='false',
                              description='start rviz2 with config/dynarray.rviz'),
    ]
    args += [DeclareLaunchArgument(arg, default_value=default, description=f'start {exe}')
             for arg, exe, default in PACKAGE_NODES]
    args += [DeclareLaunchArgument(f'{topic}_topic', default_value=topic,
                                   description=f'topic the nodes use as `{topic}`')
             for topic in REMAPPED_TOPICS]
    return args


def generate_launch_description():
    """Return the nodes of the dynamic microphone array, with their launch arguments."""
    share = FindPackageShare('dynarray_ros')
    ns = LaunchConfiguration('namespace')
    use_sim_time = LaunchConfiguration('use_sim_time')
    array_file = LaunchConfiguration('array_file')
    remaps = [(topic, LaunchConfiguration(f'{topic}_topic')) for topic in REMAPPED_TOPICS]
    overrides = {'array_file': array_file, 'use_sim_time': use_sim_time}
    extra = {'audio_capture': {'device': ParameterValue(LaunchConfiguration('device'), value_type=str)}}
    nodes = [Node(namespace=ns, package='dynarray_ros', executable=exe, name=exe, output='screen',
                  parameters=[LaunchConfiguration('params_file'), overrides, extra.get(exe, {})],
                  remappings=remaps, condition=IfCondition(LaunchConfiguration(arg)))
             for arg, exe, _ in PACKAGE_NODES]
    nodes.append(Node(namespace=ns, package='dynarray_ros', executable='simulator', name='simulator',
                      output='screen', remappings=remaps,
                      parameters=[{'array_file': array_file,
                                   'scenario_file': LaunchConfiguration('scenario_file'),
                                   'rate_factor': LaunchConfiguration('rate_factor'),
                                   'publish_clock': use_sim_time}],
                      condition=IfCondition(LaunchConfiguration('simulate'))))
    nodes.append(Node(namespace=ns, package='rviz2', executable='rviz2', name='rviz2', output='log',
                      arguments=['-d', PathJoinSubstitution([share, 'config', 'dynarray.rviz'])],
                      parameters=[{'use_sim_time': use_sim_time}],
                      condition=IfCondition(LaunchConfiguration('rviz'))))
    return LaunchDescription(_arguments(share) + [GroupAction(nodes)])
