# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

from glob import glob

from setuptools import find_packages, setup

package_name = 'zshaper_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'benchmarks', 'benchmarks.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools', 'numpy', 'scipy', 'pyyaml'],
    extras_require={
        'plot': ['matplotlib'],
        'test': ['pytest', 'hypothesis', 'matplotlib'],
    },
    zip_safe=True,
    maintainer='zshaper_ros maintainers',
    maintainer_email='maintainers@zshaper-ros.invalid',
    description='Robust input shaping designed in the z-domain, for ROS 2',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'shaper_node = zshaper_ros.ros.shaper_node:main',
            'plant_node = zshaper_ros.ros.plant_node:main',
            'mode_map_node = zshaper_ros.ros.mode_map_node:main',
            'zshaper = zshaper_ros.cli.main:main',
        ],
    },
)
