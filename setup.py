from glob import glob

from setuptools import find_packages, setup

package_name = 'particle_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(include=[package_name, f'{package_name}.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{package_name}']),
        (f'share/{package_name}', ['package.xml']),
        (f'share/{package_name}/msg_configs', glob('msg_configs/*.yaml')),
        (f'share/{package_name}/msg_configs/demo_requests',
         glob('msg_configs/demo_requests/*.yaml')),
        (f'share/{package_name}/msg_configs/sweeps', glob('msg_configs/sweeps/*.yaml')),
        (f'share/{package_name}/launch', glob('launch/*.launch.py')),
        (f'share/{package_name}/rviz', glob('rviz/*.rviz')),
        (f'share/{package_name}/foxglove', glob('foxglove/*.json')),
        (f'share/{package_name}/rosdep', glob('rosdep/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='particle_sim developers',
    maintainer_email='dev@particle-sim.invalid',
    description='Lagrangian particle tracer for rocket-chamber flows, as a ROS 2 node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'particle_sim_node = particle_sim.ros.node_start:main',
            'particle-sim = particle_sim.cli.main:main',
        ],
    },
)
