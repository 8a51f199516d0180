from setuptools import setup

package_name = 'maglev_estimator'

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
    description='Kalman filter core, augmented drift observer, estimate health (NIS) and the estimator node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'estimator = maglev_estimator.estimator_node:main',
        ],
    },
)
