from setuptools import setup

package_name = 'maglev_bench'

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
    description='Benchmarks of the node graph, their harness, the soak and the fault cases.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'pingpong = maglev_bench.pingpong:main',
        ],
        # ./maglev commands provided by this package (maglev_bringup.cli finds them here)
        'maglev.commands': [
            'bench = maglev_bench.commands.bench',
            'faults = maglev_bench.commands.faults',
            'soak = maglev_bench.commands.soak',
        ],
    },
)
