# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
#
# The rosdep keys package.xml may use, each looked up by hand in ros/rosdistro for ROS 2 Jazzy on
# Ubuntu 24.04 (noble).  test_package_xml.py accepts a dependency only if its key is listed here.
#
# sources: the version (commit) of each rosdistro file the keys were read in.
# keys: for each key
#   file        the rosdistro file that defines it
#   repository  (jazzy/distribution.yaml) the released repository that lists the package
#   release     (jazzy/distribution.yaml) the Jazzy release version of that repository
#   noble       what `rosdep install` installs on Ubuntu 24.04: apt package names, or {pip: [...]}
#               (ROS packages: the ros-jazzy-* package the buildfarm builds from the release)
#   and why the package needs it, which the test checks against the code:
#   imports     top-level Python modules this key provides
#   launched    a launch file starts an executable of this package
#   runs        the files that need it to run (a glob, relative to the package root)
#   builds      the files the build compiles with it (a glob): a build_depend
#   needed_by   keys that cannot work without this one
# not_keys: names looked up that must not be declared, and why.

sources:
  rosdep/base.yaml: 8f8e55cd3a6f055e591c8911156d447c3fcc5595
  rosdep/python.yaml: 000730dc5f916eb05b15d3f183bd1c17bf1b4722
  jazzy/distribution.yaml: 0006cdad667d515a8328dae16964acbaf8fe1ad7

keys:
  # ROS 2 packages (jazzy/distribution.yaml, release_platforms ubuntu: [noble])
  rclpy: {file: jazzy/distribution.yaml, repository: rclpy, release: 7.1.6-1,
          noble: [ros-jazzy-rclpy], imports: [rclpy]}
  rcl_interfaces: {file: jazzy/distribution.yaml, repository: rcl_interfaces, release: 2.0.3-1,
                   noble: [ros-jazzy-rcl-interfaces], imports: [rcl_interfaces]}
  builtin_interfaces: {file: jazzy/distribution.yaml, repository: rcl_interfaces, release: 2.0.3-1,
                       noble: [ros-jazzy-builtin-interfaces], imports: [builtin_interfaces]}
  rosgraph_msgs: {file: jazzy/distribution.yaml, repository: rcl_interfaces, release: 2.0.3-1,
                  noble: [ros-jazzy-rosgraph-msgs], imports: [rosgraph_msgs]}
  std_msgs: {file: jazzy/distribution.yaml, repository: common_interfaces, release: 5.3.6-1,
             noble: [ros-jazzy-std-msgs], imports: [std_msgs]}
  std_srvs: {file: jazzy/distribution.yaml, repository: common_interfaces, release: 5.3.6-1,
             noble: [ros-jazzy-std-srvs], imports: [std_srvs]}
  sensor_msgs: {file: jazzy/distribution.yaml, repository: common_interfaces, release: 5.3.6-1,
                noble: [ros-jazzy-sensor-msgs], imports: [sensor_msgs]}
  geometry_msgs: {file: jazzy/distribution.yaml, repository: common_interfaces, release: 5.3.6-1,
                  noble: [ros-jazzy-geometry-msgs], imports: [geometry_msgs]}
  nav_msgs: {file: jazzy/distribution.yaml, repository: common_interfaces, release: 5.3.6-1,
             noble: [ros-jazzy-nav-msgs], imports: [nav_msgs]}
  visualization_msgs: {file: jazzy/distribution.yaml, repository: common_interfaces, release: 5.3.6-1,
                       noble: [ros-jazzy-visualization-msgs], imports: [visualization_msgs]}
  diagnostic_msgs: {file: jazzy/distribution.yaml, repository: common_interfaces, release: 5.3.6-1,
                    noble: [ros-jazzy-diagnostic-msgs], imports: [diagnostic_msgs]}
  ament_index_python: {file: jazzy/distribution.yaml, repository: ament_index, release: 1.8.1-1,
                       noble: [ros-jazzy-ament-index-python], imports: [ament_index_python]}
  launch: {file: jazzy/distribution.yaml, repository: launch, release: 3.4.9-1,
           noble: [ros-jazzy-launch], imports: [launch]}
  launch_ros: {file: jazzy/distribution.yaml, repository: launch_ros, release: 0.26.10-1,
               noble: [ros-jazzy-launch-ros], imports: [launch_ros]}
  ros2launch: {file: jazzy/distribution.yaml, repository: launch_ros, release: 0.26.10-1,
               noble: [ros-jazzy-ros2launch], runs: 'launch/*.launch.py'}
  rviz2: {file: jazzy/distribution.yaml, repository: rviz, release: 14.1.17-1,
          noble: [ros-jazzy-rviz2], launched: true}
  ament_flake8: {file: jazzy/distribution.yaml, repository: ament_lint, release: 0.17.3-1,
                 noble: [ros-jazzy-ament-flake8], imports: [ament_flake8]}
  ament_pep257: {file: jazzy/distribution.yaml, repository: ament_lint, release: 0.17.3-1,
                 noble: [ros-jazzy-ament-pep257], imports: [ament_pep257]}

  # Python libraries (rosdep/python.yaml; each has one ubuntu entry for every release, noble included)
  python3-numpy: {file: rosdep/python.yaml, noble: [python3-numpy], imports: [numpy]}
  python3-scipy: {file: rosdep/python.yaml, noble: [python3-scipy], imports: [scipy]}
  python3-opencv: {file: rosdep/python.yaml, noble: [python3-opencv], imports: [cv2]}
  python3-yaml: {file: rosdep/python.yaml, noble: [python3-yaml], imports: [yaml]}
  python3-matplotlib: {file: rosdep/python.yaml, noble: [python3-matplotlib], imports: [matplotlib]}
  python3-sounddevice-pip: {file: rosdep/python.yaml, noble: {pip: [sounddevice]}, imports: [sounddevice]}
  python3-pytest: {file: rosdep/python.yaml, noble: [python3-pytest], imports: [pytest]}
  python3-hypothesis: {file: rosdep/python.yaml, noble: [python3-hypothesis], imports: [hypothesis]}
  python3-jsonschema: {file: rosdep/python.yaml, noble: [python3-jsonschema], imports: [jsonschema]}
  # the headers the compiled loops (C extensions over the buffer protocol) are built against
  python3-dev: {file: rosdep/python.yaml, noble: [python3-dev], builds: 'dynarray_ros/*/*.c'}

  # System libraries (rosdep/base.yaml)
  # portaudio19-dev depends on libportaudio2, the shared library sounddevice opens with ctypes
  portaudio19-dev: {file: rosdep/base.yaml, noble: [portaudio19-dev], needed_by: [python3-sounddevice-pip]}

not_keys:
  python3-pyroomacoustics-pip: 'no such key in rosdep/python.yaml (python3-pyqtgraph is followed by
    python3-pyrr-pip; no pyroomacoustics key elsewhere): bench/pra_rooms.py imports it, requirements.txt
    installs it, test/evaluation/test_pra_rooms.py skips without it'
  python3-sounddevice: 'no such key in rosdep/python.yaml: python3-sortedcollections-pip is followed by
    python3-sounddevice-pip'
  libportaudio2: 'no such key in rosdep/base.yaml: libpopt-dev is followed by libpq-dev'
  portaudio: 'rosdep/base.yaml resolves it to libportaudio-dev on ubuntu, the PortAudio v18 headers that
    no release since trusty ships; apt on noble cannot install it'
  python3-numba: 'rosdep/python.yaml maps it for debian and for ubuntu bionic and focal only; noble has no
    entry (and there is no python3-numba-pip key: python3-numba is followed by python3-numpy), so
    rosdep cannot install it for Jazzy and the package cannot depend on numba'
