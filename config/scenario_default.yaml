# Simulated scene for the `simulator` node and the `demo` (see dynarray_ros/simulation_scenario.py).
# World frame = the array file's world frame (odom); metres, radians, seconds, dB SPL.
# Wireless microphones are linked to the array file by name: channel, fiducial id, marker size and the
# microphone's offset in the marker frame come from there.
seed: 7
room:
  dimensions: [8.0, 8.0, 3.0]      # shoebox, m
  origin: [-4.0, -4.0, 0.0]        # world position of the room's minimum corner
  rt60: 0.25                       # reverberation time, s
  # floor_reflection: 0.5          # floor pressure reflection coefficient (a carpet); default: as the walls
source:
  position: [1.2, 0.7, 1.0]        # world frame
  signal: noise                    # a kind understood by acoustic_simulator.source_signal
  level_db: 65.0                   # at 1 m
noise:
  ambient_db: 35.0                 # diffuse ambient (ventilation-like) noise
  ego_db: 40.0                     # robot fan, at 1 m from ego_position
  ego_position: [-0.2, 0.0, 0.4]   # base frame
camera:                            # the robot's simulated camera (mounted as in the array file)
  width: 640
  height: 480
  fx: 520.0
  fy: 520.0
  rate_hz: 3.0                     # images per simulated second
  pixel_noise: 2.0                 # grey-level noise (std, 0..255)
  encoding: mono8                  # or bgr8, rgb8, bayer_rggb8 (bggr, gbrg, grbg): the raw mosaic
robot:
  start: {position: [-1.0, 0.0], yaw: 0.0}
  max_linear_speed: 0.5            # m/s
  max_angular_speed: 1.5           # rad/s
wireless_microphones:              # fiducial poses; the marker face looks at face_towards (kept upright)
  - {name: wireless_a, marker_position: [2.0, -0.6, 0.95], face_towards: [-0.5, 0.3, 1.0]}
  - {name: wireless_b, marker_position: [1.8, 1.2, 1.6], face_towards: [-0.5, 0.3, 1.0]}
tour:                              # base positions, final yaw, dwell time at each stop
  - {position: [-0.2, -1.2], yaw: 0.62, dwell: 2.5}
  - {position: [-1.1, -0.9], yaw: 0.38, dwell: 2.5}
  - {position: [-1.3, 0.6], yaw: -0.09, dwell: 2.5}
  - {position: [-0.5, 1.4], yaw: -0.43, dwell: 2.5}
