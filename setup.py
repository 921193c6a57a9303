# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Build script of the dynarray_ros ament_python package."""

from glob import glob

from setuptools import Extension, find_packages, setup

PACKAGE = 'dynarray_ros'

# executable name -> module:function; every one is a `ros2 run dynarray_ros <name>`
EXECUTABLES = {
    'audio_capture': 'dynarray_ros.ros.audio_capture:main',
    'mic_localizer': 'dynarray_ros.ros.mic_localizer:main',
    'source_localizer': 'dynarray_ros.ros.source_localizer:main',
    'simulator': 'dynarray_ros.ros.simulator:main',
    'demo': 'dynarray_ros.ros.demo:main',
    'mic_discovery': 'dynarray_ros.ros.mic_discovery:main',
    'calibrate_camera': 'dynarray_ros.cli.calibrate_camera:main',
    'check_array': 'dynarray_ros.cli.check_array:main',
    'evaluate': 'dynarray_ros.cli.evaluate:main',
    'make_markers': 'dynarray_ros.cli.make_markers:main',
    'calibrate_latency': 'dynarray_ros.cli.calibrate_latency:main',
}

# compiled loops (plain C over the buffer protocol: no numpy headers, so any numpy the robot has works)
EXTENSIONS = [
    Extension('dynarray_ros.acoustics.gather_loops', ['dynarray_ros/acoustics/gather_loops.c'],
              extra_compile_args=['-O3'], depends=['dynarray_ros/acoustics/buffer_checks.h']),
    Extension('dynarray_ros.acoustics.level_loops', ['dynarray_ros/acoustics/level_loops.c'],
              extra_compile_args=['-O3'], depends=['dynarray_ros/acoustics/buffer_checks.h']),
    Extension('dynarray_ros.acoustics.evidence_loops', ['dynarray_ros/acoustics/evidence_loops.c'],
              extra_compile_args=['-O3'], depends=['dynarray_ros/acoustics/buffer_checks.h']),
]

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.py')),
    ],
    install_requires=['setuptools'],
    ext_modules=EXTENSIONS,
    zip_safe=False,
    maintainer='dynarray_ros developers',
    maintainer_email='dynarray-ros@example.org',
    description='Dynamic microphone arrays: fiducial-tracked wireless microphones fused with '
                'on-board microphones for 3D sound source localization.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()],
    },
)
