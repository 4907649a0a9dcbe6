"""ament_python / pip build of esdi_ros.

colcon honours setup.cfg and puts the console scripts into lib/esdi_ros (what
``ros2 run`` looks for); pip ignores ``install_scripts`` and puts them into bin/.
"""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'esdi_ros'

#: executable name -> module with a ``main()``; one per node, the ``container`` (several nodes in
#: one process) and the ``esdi`` tool.
EXECUTABLES = {
    'plant': 'esdi_ros.nodes.plant',
    'sensor': 'esdi_ros.nodes.sensor',
    'highpass': 'esdi_ros.nodes.highpass',
    'controller': 'esdi_ros.nodes.controller',
    'recorder': 'esdi_ros.nodes.recorder',
    'replay': 'esdi_ros.nodes.replay',
    'siso_plant': 'esdi_ros.nodes.siso_plant',
    'es_controller': 'esdi_ros.nodes.es_controller',
    'field_map': 'esdi_ros.nodes.field_map',
    'fleet_clock': 'esdi_ros.nodes.fleet_clock',
    'container': 'esdi_ros.nodes.container',
    'esdi': 'esdi_ros.cli',
}

#: the third-party distributions the package imports at run time (PyPI names)
INSTALL_REQUIRES = ['setuptools', 'numpy', 'scipy', 'numba', 'distributed', 'PyYAML', 'matplotlib', 'pillow', 'tqdm',
                    'mcap', 'mcap-ros2-support', 'zstandard', 'lz4']
#: the ROS 2 Jazzy wheels that provide rclpy and the message packages (requirements.txt)
ROS_WHEELS = ['ros-jazzy-rclpy[fastrtps]', 'ros-jazzy-common-interfaces']

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', sorted(glob('config/*.yaml'))),
        ('share/' + PACKAGE + '/config/maps', sorted(f for f in glob('config/maps/*') if not f.endswith('.py'))),
        ('share/' + PACKAGE + '/launch', sorted(glob('launch/*.launch.yaml'))),
    ],
    # What the package imports at run time (test/test_packaging.py checks it against the imports,
    # requirements.txt and package.xml); zstandard and lz4: mcap's chunk compression (core/bag.py).
    install_requires=INSTALL_REQUIRES,
    # The ROS 2 Python packages (rclpy, the message packages) as the PyPI wheels; a ROS install
    # (apt, colcon) has them already, so they are not forced on a plain `pip install .`.
    extras_require={'ros': ROS_WHEELS},
    zip_safe=True,
    maintainer='esdi_ros developers',
    maintainer_email='esdi@example.org',
    description='Extremum-seeking source seeking with double integrators, on ROS 2 Jazzy.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [f'{name} = {module}:main' for name, module in EXECUTABLES.items()],
    },
)
