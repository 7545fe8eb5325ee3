"""ament_python package: kinematics core, live node, simulator and CLI of the Sinaflex console."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'sinaflex_master_kinematics'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.xml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        # The console URDF (default geometry) and the viewers' layouts (docs/viewers.md).
        ('share/' + package_name + '/urdf', glob('urdf/*.urdf')),
        ('share/' + package_name + '/viewers', glob('viewers/*.json') + glob('viewers/*.rviz')),
    ],
    install_requires=['setuptools', 'numpy', 'PyYAML'],
    zip_safe=True,
    maintainer='Sinaflex master console developers',
    maintainer_email='maintainers@sinaflex-console.org',
    description='Kinematics core, live kinematics node, console simulator and CLI of the '
                'Sinaflex master console handles.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'sinaflex-kinematics = sinaflex_master_kinematics.cli:main',
            'kinematics_node = sinaflex_master_kinematics.ros.kinematics_node:main',
            'console_simulator = sinaflex_master_kinematics.ros.console_simulator:main',
            'dexterity_monitor = sinaflex_master_kinematics.ros.dexterity_monitor:main',
        ],
    },
)
