"""ament_python package definition: one executable per node and offline tool in lib/scp_ros."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'scp_ros'

# name -> module:function; each lands in install/scp_ros/lib/scp_ros/<name> for `ros2 run`.
EXECUTABLES = {
    'simulate': 'scp_ros.cli.simulate:main',
    'identify': 'scp_ros.cli.identify:main',
    'characterize': 'scp_ros.cli.characterize:main',
    'experiment': 'scp_ros.cli.experiment:main',
    'plant_sim': 'scp_ros.nodes.plant_sim:main',
    'sensor_bridge': 'scp_ros.nodes.sensor_bridge:main',
    'mpc_controller': 'scp_ros.nodes.mpc_controller:main',
    'setpoint': 'scp_ros.nodes.setpoint:main',
    'recorder': 'scp_ros.nodes.recorder:main',
    'compose': 'scp_ros.cli.compose:main',
    'plot': 'scp_ros.cli.plot:main',
    'bag_finish': 'scp_ros.cli.bag_finish:main',
    'virtual_device': 'scp_ros.cli.virtual_device:main',
}

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=[PACKAGE, PACKAGE + '.*']),  # not test/ nor benchmarks/
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml', 'LICENSE']),
        ('share/' + PACKAGE + '/config', sorted(glob('config/*.yaml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='scp_ros maintainers',
    maintainer_email='scp_ros@example.org',
    description='MPC + TDE position-stiffness control of an antagonistic SCP-muscle joint',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()],
    },
)
