from setuptools import setup

package_name = 'maglev_console'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name],
    # the page and its vendored plotting library (uPlot, MIT, with its LICENSE) are package
    # data: the console serves them from the installed package, nothing from the internet
    package_data={package_name: ['static/*.html', 'static/*.js', 'static/*.css',
                                 'static/vendor/uplot/*']},
    include_package_data=True,
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='maglev developers',
    maintainer_email='maglev@example.com',
    description="The rig operator's console: a live web page for one rig (aiohttp, WebSocket, uPlot).",
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'console = maglev_console.server:main',
        ],
    },
)
