from setuptools import setup

package_name = 'maglev_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='maglev developers',
    maintainer_email='maglev@example.com',
    description='Offline simulation engine of the levitation rig, the sim node and the board emulator.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'board_emulator = maglev_sim.board_emulator:main',
            'sim = maglev_sim.sim_node:main',
        ],
    },
)
