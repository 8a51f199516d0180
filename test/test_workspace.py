"""Checks of the workspace itself: package layout, purity of the model, the
messages, what is installed, the run environment, the CLI and the process
helper of conftest.py."""

import ast
import configparser
import importlib
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ElementTree

import pytest
from catkin_pkg.package import parse_package

PYTHON_PACKAGES = ['maglev_model', 'maglev_ros', 'maglev_sim', 'maglev_estimator',
                   'maglev_control', 'maglev_driver', 'maglev_analysis', 'maglev_bringup', 'maglev_console', 'maglev_bench']
ALL_PACKAGES = ['maglev_msgs'] + PYTHON_PACKAGES

# Packages in which no module may touch ROS (docs/architecture.md).
PURE_PACKAGES = ['maglev_model']
ROS_MODULES = ('rclpy', 'maglev_ros')
ROS_MODULE_SUFFIXES = ('_msgs', '_srvs')


def test_every_package_is_in_src(repo_root):
    found = sorted(p.parent.name for p in (repo_root / 'src').glob('*/package.xml'))
    assert found == sorted(ALL_PACKAGES)


@pytest.mark.parametrize('package', ALL_PACKAGES)
def test_package_xml_is_valid(repo_root, package):
    manifest = parse_package(str(repo_root / 'src' / package / 'package.xml'))
    manifest.validate()
    assert manifest.name == package
    assert manifest.package_format == 3


@pytest.mark.parametrize('package', PYTHON_PACKAGES)
def test_python_package_layout(repo_root, package):
    root = repo_root / 'src' / package
    for relative in ('setup.py', 'setup.cfg', f'resource/{package}', f'{package}/__init__.py'):
        assert (root / relative).is_file(), f'{package}: missing {relative}'
    build_type = ElementTree.parse(root / 'package.xml').find('export/build_type').text
    assert build_type == 'ament_python'
    setup_cfg = configparser.ConfigParser()
    setup_cfg.read(root / 'setup.cfg')
    assert setup_cfg['develop']['script_dir'] == f'$base/lib/{package}'
    assert setup_cfg['install']['install_scripts'] == f'$base/lib/{package}'


def test_model_package_depends_on_no_ros(repo_root):
    manifest = parse_package(str(repo_root / 'src' / 'maglev_model' / 'package.xml'))
    dependencies = {d.name for d in manifest.exec_depends + manifest.build_depends}
    assert dependencies == {'python3-numpy', 'python3-scipy', 'python3-yaml', 'python3-control', 'python3-numba'}


def imported_modules(path):
    """Top-level names of the modules a Python file imports (absolute imports)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (alias.name.split('.')[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module.split('.')[0]


def _is_ros_package(name):
    """A name resolved by the ROS workspace (a package.xml dependency), not by pip."""
    return (name.startswith('maglev_') or name in ('rclpy', 'rosidl_runtime_py', 'builtin_interfaces')
            or name.endswith(ROS_MODULE_SUFFIXES + ('_interfaces',)))


@pytest.mark.parametrize('package', PYTHON_PACKAGES)
def test_package_xml_declares_every_ros_package_it_imports(repo_root, package):
    """package.xml lists exactly what the code needs (ros2/examples): every ROS package a
    module imports, first-party ones included, is an exec_depend (or depend)."""
    manifest = parse_package(str(repo_root / 'src' / package / 'package.xml'))
    declared = {d.name for d in manifest.exec_depends}
    missing = sorted({f'{name} ({path.relative_to(repo_root)})'
                      for path in sorted((repo_root / 'src' / package / package).rglob('*.py'))
                      for name in imported_modules(path)
                      if _is_ros_package(name) and name != package and name not in declared})
    assert not missing, f'{package}/package.xml does not declare: ' + ', '.join(missing)


@pytest.mark.parametrize('package', PURE_PACKAGES)
def test_pure_packages_import_no_ros(repo_root, package):
    offenders = [f'{path.relative_to(repo_root)}: {name}'
                 for path in sorted((repo_root / 'src' / package).rglob('*.py'))
                 for name in imported_modules(path)
                 if name in ROS_MODULES or name.endswith(ROS_MODULE_SUFFIXES)]
    assert not offenders, 'ROS imports in a pure package:\n' + '\n'.join(offenders)


@pytest.mark.parametrize('package', ALL_PACKAGES)
def test_package_is_installed(repo_root, package):
    share = repo_root / 'install' / package / 'share'
    assert (share / package / 'package.xml').is_file()
    assert (share / 'ament_index' / 'resource_index' / 'packages' / package).is_file()


@pytest.mark.parametrize('package', PYTHON_PACKAGES)
def test_console_scripts_land_in_lib_package(repo_root, package):
    """`ros2 run <pkg> <exe>` looks in install/<pkg>/lib/<pkg>/."""
    install = repo_root / 'install' / package
    entry_points = configparser.ConfigParser(interpolation=None)
    entry_points.optionxform = str
    entry_points.read(install.glob(f'lib/python3.11/site-packages/{package}-*.egg-info/'
                                   'entry_points.txt'))
    scripts = entry_points['console_scripts'] if entry_points.has_section('console_scripts') else {}
    for name in scripts:
        executable = install / 'lib' / package / name
        assert os.access(executable, os.X_OK), f'{executable} missing or not executable'


def test_plant_file_is_installed(repo_root, config_dir):
    from ament_index_python.packages import get_package_share_directory

    installed = os.path.join(get_package_share_directory('maglev_model'), 'config', 'plant.yaml')
    assert open(installed, 'rb').read() == (config_dir / 'plant.yaml').read_bytes()


def interface_fields(path):
    """(field names, constant names) of each section of a .msg/.srv file."""
    sections = []
    for text in path.read_text().split('\n---'):
        fields, constants = [], []
        for line in text.splitlines():
            line = line.split('#', 1)[0].strip()
            if not line:
                continue
            if '=' in line:
                constants.append(line.split()[1].split('=')[0])
            else:
                fields.append(line.split()[1])
        sections.append((fields, constants))
    return sections


def message_files(repo_root, kind):
    return sorted((repo_root / 'src' / 'maglev_msgs' / kind).glob(f'*.{kind}'))


def test_generated_messages_match_their_definitions(repo_root):
    files = message_files(repo_root, 'msg')
    assert files
    module = importlib.import_module('maglev_msgs.msg')
    for path in files:
        [(fields, constants)] = interface_fields(path)
        message_type = getattr(module, path.stem)
        assert list(message_type.get_fields_and_field_types()) == fields, path.name
        for constant in constants:
            assert hasattr(message_type, constant), f'{path.name}: {constant}'


def test_generated_services_match_their_definitions(repo_root):
    files = message_files(repo_root, 'srv')
    assert files
    module = importlib.import_module('maglev_msgs.srv')
    for path in files:
        request, response = interface_fields(path)
        service_type = getattr(module, path.stem)
        for (fields, constants), part in ((request, service_type.Request),
                                          (response, service_type.Response)):
            assert list(part.get_fields_and_field_types()) == fields, path.name
            for constant in constants:
                assert hasattr(part, constant), f'{path.name}: {constant}'


def test_messages_round_trip_through_serialization(repo_root):
    from rclpy.serialization import deserialize_message, serialize_message
    from maglev_msgs.msg import RawSample

    module = importlib.import_module('maglev_msgs.msg')
    for path in message_files(repo_root, 'msg'):
        message_type = getattr(module, path.stem)
        message = message_type()
        assert deserialize_message(serialize_message(message), message_type) == message

    sample = RawSample(seq=42, period=1e-3, current=0.764, hall=[1.257, 1.256, 1.247, 1.251],
                       slider_position=[0.1, -0.2], slider_velocity=[0.225, 0.0],
                       coil_voltage=3.49, slider_command=[0.2, 0.0], enabled=True,
                       flags=RawSample.FLAG_ON_SUPPORT | RawSample.FLAG_SATURATED_ADC)
    sample.header.frame_id = 'magnet'
    sample.header.stamp.sec = 7
    copy = deserialize_message(serialize_message(sample), RawSample)
    assert copy == sample
    assert copy.hall.tolist() == [1.257, 1.256, 1.247, 1.251]
    assert copy.flags & RawSample.FLAG_ON_SUPPORT


def test_run_environment_keeps_dds_on_this_host(ros_env):
    assert ros_env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 'ROS_STATIC_PEERS' not in ros_env
    assert 0 <= int(ros_env['ROS_DOMAIN_ID']) <= 232


def test_cli_lists_commands_for_an_unknown_command(ros_env):
    result = subprocess.run([sys.executable, '-m', 'maglev_bringup.cli', 'no-such-command'],
                            env=ros_env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "unknown command 'no-such-command'" in result.stderr
    assert '  test ' in result.stderr


def test_commands_follow_the_protocol():
    import argparse

    from maglev_bringup import cli

    for name in cli.command_names():
        module = cli.load(name)
        assert isinstance(module.HELP, str) and '\n' not in module.HELP.strip(), name
        assert callable(module.run), name
        module.add_arguments(argparse.ArgumentParser())


PUBLISHER = '''
import itertools

import rclpy
from rclpy.executors import ExternalShutdownException
from maglev_msgs.msg import RawSample

rclpy.init()
node = rclpy.create_node('workspace_test_publisher', namespace='workspace_test')
publisher = node.create_publisher(RawSample, 'raw_sample', 10)
counter = itertools.count()
node.create_timer(0.05, lambda: publisher.publish(RawSample(seq=next(counter), current=0.764)))
print('publishing', flush=True)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
'''


@pytest.mark.graph
def test_message_crosses_processes_and_publisher_stops_cleanly(ros_process):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from maglev_msgs.msg import RawSample

    publisher = ros_process([sys.executable, '-c', PUBLISHER])
    assert publisher.wait_for_output('publishing', timeout=30), publisher.output()

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('workspace_test_subscriber', namespace='workspace_test',
                                 context=context)
        received = []
        node.create_subscription(RawSample, 'raw_sample', received.append, 10)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + 20
        while not received and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    assert received, 'no RawSample received\n' + publisher.output()
    assert received[0].current == pytest.approx(0.764)
    assert publisher.stop() == 0, publisher.output()


STUBBORN = '''
import signal, subprocess, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
signal.signal(signal.SIGTERM, signal.SIG_IGN)
subprocess.Popen(['sleep', '60'])
print('started', flush=True)
time.sleep(60)
'''


def test_process_helper_escalates_to_sigkill_on_the_whole_group(ros_process):
    process = ros_process([sys.executable, '-c', STUBBORN], sigint_timeout=0.5,
                          sigterm_timeout=0.5)
    assert process.wait_for_output('started', timeout=30), process.output()
    assert len(process.group_members()) == 2
    assert process.stop() == -signal.SIGKILL
    assert process.group_members() == []


def test_process_helper_returns_at_once_when_the_process_ended(ros_process):
    process = ros_process([sys.executable, '-c', 'pass'])
    process.popen.wait(timeout=30)
    start = time.monotonic()
    assert process.stop() == 0
    assert time.monotonic() - start < 1.0
