from glob import glob

from setuptools import find_packages, setup

package_name = 'pneumatic_rig'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/config/scenarios', glob('config/scenarios/*.yaml')),
        ('share/' + package_name + '/config/examples', glob('config/examples/*.yaml')),
    ],
    install_requires=['setuptools', 'pneumatic_rig_model', 'numpy', 'scipy', 'pyyaml'],
    zip_safe=True,
    maintainer='Pneumatic rig emulator team',
    maintainer_email='pneumatic-rig@example.com',
    description='ROS 2 nodes and tools emulating pneumatic servo positioning rigs.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'pneumatic-rig = pneumatic_rig.cli.main:main',
            'plant_simulator = pneumatic_rig.nodes.plant_simulator:main',
            'valve_driver = pneumatic_rig.nodes.valve_driver:main',
            'controller = pneumatic_rig.nodes.controller:main',
            'reference = pneumatic_rig.nodes.reference:main',
        ],
        'pytest11': ['pneumatic_rig = pneumatic_rig.testing.harness'],
    },
)
