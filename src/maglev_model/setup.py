from glob import glob

from setuptools import setup

package_name = 'maglev_model'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # The workspace's config/*.yaml (plant and node parameter files).
        ('share/' + package_name + '/config', glob('../../config/*.yaml')),
        ('share/' + package_name + '/config/scenarios', glob('../../config/scenarios/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='maglev developers',
    maintainer_email='maglev@example.com',
    description='Plant parameters, validation, non-linear and linear plant, Hall models, discretisation and design maths (LQR, Kalman, delay); no ROS.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
        ],
    },
)
