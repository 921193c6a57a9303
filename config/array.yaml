# Array description: the default `array_file` of every dynarray_ros node.
sample_rate: 11025            # Hz
packet_samples: 2048
speed_of_sound: 343.0         # m/s
frames: {world: odom, base: base_link}
camera:
  frame: camera_optical
  position: [0.10, 0.0, 1.05]            # camera in base frame, metres
  orientation: [-0.5, 0.5, -0.5, 0.5]    # quaternion x,y,z,w rotating optical-frame vectors into base frame
fiducials:
  dictionary: DICT_4X4_50                # any OpenCV predefined dictionary name
  size: 0.12                             # side of the black square, metres
microphones:
  - {name: robot_left,  channel: 0, mount: robot, position: [0.0, 0.15, 1.2]}     # base frame
  - {name: robot_right, channel: 1, mount: robot, position: [0.0, -0.15, 1.2]}
  - {name: wireless_a,  channel: 2, mount: fiducial, fiducial_id: 7, offset: [0.0, -0.1, 0.0]}  # marker frame
  - {name: wireless_b,  channel: 3, mount: fiducial, fiducial_id: 8, offset: [0.0, -0.1, 0.0]}
grid: {min: [-3.0, -3.0, 0.0], max: [3.0, 3.0, 3.0], resolution: 0.1}   # world frame, metres
ego_noise: [[-0.2, 0.0, 0.4]]   # the robot's fan, base frame, metres (as the simulator's scenario)
