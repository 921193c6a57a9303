# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
#
# Parameters of a live robot, for every node of this package:
#   ros2 launch dynarray_ros dynarray.launch.py params_file:=<copy of this file> ...
#   ros2 run dynarray_ros mic_localizer --ros-args --params-file config/live.yaml
# The values are the nodes' own defaults, which are chosen for live operation (bounded queues and lag),
# written out so a robot's copy starts from them; edit the copy for the robot. The A/D device is the
# launch file's `device` argument (or `-p device:=...`).
# `/**/<node>` matches the node in any namespace; test/ros/test_params_files.py checks that every key
# here is a parameter the node declares.

/**:
  ros__parameters:
    use_sim_time: false             # stamps from the system clock (the launch file's use_sim_time wins)

/**/audio_capture:
  ros__parameters:
    latency: high                   # PortAudio's larger buffer: fewer overruns on a loaded computer
    queue_size: 64                  # blocks between the audio callback and the publisher
    qos_depth: 50                   # reliable audio publisher depth
    device_start_timeout: 5.0       # s for the first block after opening
    retry_initial: 0.5              # s before the first re-open of a lost device
    retry_max: 10.0                 # s, longest wait between re-open attempts

/**/mic_localizer:
  ros__parameters:
    pose_type: odometry             # robot pose from nav_msgs/Odometry on `odom`; nav2: pose_with_covariance
                                    # with the remap odom:=amcl_pose (the world frame is then `map`)
    max_image_lag: 1.0              # s: older images are skipped while a newer one waits (bounded lag)
    queue_size: 100                 # images waiting for the worker; the oldest is dropped beyond
    odom_wait: 1.0                  # s an image waits for odometry covering its stamp
    image_qos: sensor_data          # best effort: any camera connects; reliable: reliable cameras, no loss
    rectified: false                # true for image_rect remapped onto image_raw (P used, no distortion)
    compressed: false               # true: CompressedImage (jpeg, png) on image_raw/compressed instead

/**/source_localizer:
  ros__parameters:
    pose_type: odometry             # as mic_localizer's: both must see the same world frame
    queue_size: 200                 # packets waiting for fusion (37 s of the shipped array's audio)
    audio_qos_depth: 200            # reliable audio subscription depth
    odom_wait: 1.0                  # s a packet waits for odometry covering its stamp
    mic_wait: 2.0                   # s a packet waits for the images up to its stamp
    mic_timeout: 2.0                # s a wireless microphone position stays usable

/**/mic_discovery:
  ros__parameters:
    pose_type: odometry             # as mic_localizer's
    cmd_vel_stamped: true           # geometry_msgs/TwistStamped, as Jazzy's diff_drive_controller takes
    timeout: 120.0                  # s, give up the search whatever the rotation
    odom_timeout: 10.0              # s without odometry before the search fails (and stops the robot)
