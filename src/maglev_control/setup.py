from setuptools import setup

package_name = 'maglev_control'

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
    description='LQR/LQG/LQI levitation control, mode machine, conveyance trajectory and 2-DOF servo, and the controller node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'controller = maglev_control.controller_node:main',
        ],
    },
)
