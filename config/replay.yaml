# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
#
# Parameters for a bag replay (`ros2 bag play --clock ...`): every recorded image and packet is processed
# whatever the replay speed, on the bag's clock, so a replay gives the same answer at any speed.
#   ros2 launch dynarray_ros dynarray.launch.py params_file:=$(ros2 pkg prefix dynarray_ros)/share/dynarray_ros/config/replay.yaml
# A replay has audio, images and odometry in the bag: audio_capture and mic_discovery are not started.
# test/ros/test_params_files.py checks that every key here is a parameter the node declares.

/**:
  ros__parameters:
    use_sim_time: true              # the bag's /clock (play with --clock)

/**/mic_localizer:
  ros__parameters:
    max_image_lag: 0.0              # never skip an image however late: results independent of speed
    queue_size: 1000                # the largest image backlog allowed
    image_qos: reliable             # a fast replay's image bursts arrive without loss (reliable publishers)

/**/source_localizer:
  ros__parameters:
    queue_size: 100000              # never drop a packet (about 5 h of the shipped array's audio)
    audio_qos_depth: 1000           # a fast replay bursts packets faster than one spin takes them
    progress_timeout: 3600.0        # wait for every image however late: results independent of speed
    extraction.period: 0.0          # extract after every packet: one source per packet at any speed
