# Simulated robot team for `demo --robots N` and the `simulator` node's robot_index (see
# dynarray_ros/simulation/simulation_scenario.py): one room, source and pair of wireless microphones, and
# per robot a start pose and a tour in its own part of the room (one simulator process per robot).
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
robot:                             # speed limits of every robot of the team
  max_linear_speed: 0.5            # m/s
  max_angular_speed: 1.5           # rad/s
wireless_microphones:              # face west: robot 1's camera sees both, robot 2's wireless_b, robot 3's wireless_a
  - {name: wireless_a, marker_position: [2.0, -0.6, 0.95], face_towards: [-0.5, 0.3, 1.0]}
  - {name: wireless_b, marker_position: [1.8, 1.2, 1.6], face_towards: [-0.5, 0.3, 1.0]}
team:                              # robot k of the demo is entry k - 1 (simulator robot_index k - 1)
  - start: {position: [-1.0, 0.0], yaw: 0.0}          # robot 1: west of the source, facing east
    tour:
      - {position: [-0.2, -1.2], yaw: 0.62, dwell: 2.5}
      - {position: [-1.1, -0.9], yaw: 0.38, dwell: 2.5}
      - {position: [-1.3, 0.6], yaw: -0.09, dwell: 2.5}
  - start: {position: [2.7, -2.6], yaw: 2.0}          # robot 2: south-east, sees wireless_b
    tour:
      - {position: [2.8, -1.6], yaw: 2.3, dwell: 2.5}
      - {position: [2.2, -2.7], yaw: 1.9, dwell: 2.5}
      - {position: [1.4, -2.6], yaw: 1.5, dwell: 2.5}
  - start: {position: [2.7, 2.6], yaw: -2.2}          # robot 3: north-east, sees wireless_a
    tour:
      - {position: [2.8, 1.9], yaw: -2.6, dwell: 2.5}
      - {position: [2.2, 2.7], yaw: -2.0, dwell: 2.5}
      - {position: [1.2, 2.7], yaw: -1.6, dwell: 2.5}
