from setuptools import setup

package_name = 'maglev_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name, package_name + '.commands'],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='maglev developers',
    maintainer_email='maglev@example.com',
    description='Entry scripts that start and reap the node graph, and the ./maglev command line.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim_rig = maglev_bringup.sim_rig:main',
            'rig = maglev_bringup.rig:main',
            'composed = maglev_bringup.composed:main',
        ],
    },
)
