"""Recorder: bags written from the running graph read back with rosbags.

Graph tests start the installed ``recorder`` executable and a publisher
process (RawSample at 1 kHz), stop the recorder with a signal and read the
bag with ``rosbags.rosbag2.Reader`` and the registered maglev_msgs types.
"""

import json
import os
import re
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest
import yaml

from maglev_analysis import bagio
from maglev_analysis.bagwriter import SplitBagWriter

RS = 'maglev_msgs/msg/RawSample'

PUBLISHER = r'''
import sys, time, rclpy
from maglev_msgs.msg import RawSample, GroundTruth, StateEstimate, ActuatorCommand
from maglev_ros import qos
n, rate, ntopics = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
rclpy.init()
node = rclpy.create_node('test_publisher')
kinds = [('raw_sample', RawSample), ('ground_truth', GroundTruth),
         ('state_estimate', StateEstimate), ('actuator_command', ActuatorCommand)][:ntopics]
pubs = [(node.create_publisher(T, name, qos.CONTROL), T()) for name, T in kinds]
deadline = time.monotonic() + 30
while any(p.get_subscription_count() < 1 for p, _ in pubs) and time.monotonic() < deadline:
    time.sleep(0.01)
time.sleep(0.3)
print('publishing', flush=True)
t0 = time.monotonic()
for k in range(n):
    target = t0 + k / rate
    while True:
        now = time.monotonic()
        if now >= target:
            break
        time.sleep(min(target - now, 0.0005))
    for pub, msg in pubs:
        msg.seq = k
        msg.header.stamp = node.get_clock().now().to_msg()
        pub.publish(msg)
    if k % 100 == 0:
        print(f'sent {k} {time.time():.6f}', flush=True)
elapsed = time.monotonic() - t0
print(f'published {n} per topic in {elapsed:.3f} s', flush=True)
time.sleep(0.5)
node.destroy_node()
rclpy.shutdown()
'''


def _recorder_cmd(repo_root, out, name, *overrides):
    exe = repo_root / 'install/maglev_analysis/lib/maglev_analysis/recorder'
    args = [exe, '--ros-args', '--params-file', repo_root / 'config/recorder.yaml',
            '-p', f'output_dir:={out}', '-p', f'bag_name:={name}']
    for o in overrides:
        args += ['-p', o]
    return args


def _graph_env(ros_env, k):
    """The environment with a DDS domain of its own for graph test ``k``: 101..230 (outside
    the 1..100 that ./maglev picks from its pid), varied by this pytest's pid so that
    concurrent runs of the suite by several engineers do not share it."""
    env = dict(ros_env)
    env['ROS_DOMAIN_ID'] = str(101 + (os.getpid() * 13 + k) % 130)
    return env


def _read_seqs(bag, topic='/raw_sample'):
    seqs, stamps = [], []
    for _topic, stamp, msg in bagio.read_messages(bag, [topic]):
        seqs.append(int(msg.seq))
        stamps.append(stamp)
    return seqs, stamps


def _check_metadata(bag: Path):
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    for rel in info['relative_file_paths']:
        assert (bag / rel).is_file(), rel
    assert [f['path'] for f in info['files']] == info['relative_file_paths']
    assert info['message_count'] == sum(f['message_count'] for f in info['files'])
    assert info['message_count'] == sum(t['message_count'] for t in info['topics_with_message_count'])
    return info


def _rosidl_hash(repo_root, msg):
    desc = json.loads((repo_root / f'install/maglev_msgs/share/maglev_msgs/msg/{msg}.json').read_text())
    return next(h['hash_string'] for h in desc['type_hashes']
                if h['type_name'] == f'maglev_msgs/msg/{msg}')


# ----------------------------------------------------------------------------
# pure parts


def test_recorder_types_match_rosidl_hashes(repo_root):
    store = bagio.typestore()
    for msg in ('RawSample', 'GroundTruth', 'StateEstimate', 'ActuatorCommand',
                'ControllerStatus', 'MoveProgress'):
        assert store.hash_rihs01(f'maglev_msgs/msg/{msg}') == _rosidl_hash(repo_root, msg)


def _raw_sample(store, k):
    T = store.types
    msg = T[RS](header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=k // 1000, nanosec=0),
                                                  frame_id='magnet'),
                seq=k, period=1e-3, current=0.7, hall=[1.25] * 4, slider_position=[0.0, 0.0],
                slider_velocity=[0.0, 0.0], coil_voltage=3.5, slider_command=[0.0, 0.0],
                enabled=True, flags=0)
    import numpy as np
    for field in ('hall', 'slider_position', 'slider_velocity', 'slider_command'):
        setattr(msg, field, np.asarray(getattr(msg, field), dtype=float))
    return store.serialize_cdr(msg, RS)


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_recorder_split_writer_rules(tmp_path):
    """Files split by receive time and by size; metadata.yaml lists every closed file."""
    store = bagio.typestore()
    clock = FakeClock()
    bag = tmp_path / 'bag'
    w = SplitBagWriter(bag, store, split_size=0, split_duration=0.5, chunk_period=0.2, clock=clock)
    h = w.add_topic('/raw_sample', RS)
    n = 0
    # 1) duration rule: 1 message per ms of receive time
    for k in range(1200):
        w.write(h, 10**9 + k * 10**6, _raw_sample(store, n)); n += 1
        w.poll()
    files_after_duration = w.stats.files_closed
    assert files_after_duration == 2  # 0.5 s spans of receive time
    # 2) size rule (constant stamps: the duration rule does not fire)
    w.rotate()
    w.split_size = 50_000
    size0 = w.stats.files_closed
    for k in range(600):
        w.write(h, 4 * 10**9, _raw_sample(store, n)); n += 1
        w.poll()
    assert w.stats.files_closed - size0 == 1  # 338 RawSamples of 148 bytes reach 50 000
    # metadata on disk covers every closed file while the writer is open
    info = _check_metadata(bag)
    assert info['message_count'] == w.stats.messages_closed
    assert [f['message_count'] for f in info['files'][:2]] == [501, 501]
    h2 = w.add_topic('/other', 'std_msgs/msg/String')
    w.write(h2, 5 * 10**9, store.serialize_cdr(store.types['std_msgs/msg/String'](data='x'),
                                                'std_msgs/msg/String'))
    w.close()
    info = _check_metadata(bag)
    assert info['message_count'] == n + 1
    assert sorted(p.name for p in bag.glob('*.mcap')) == sorted(info['relative_file_paths'])
    seqs, _ = _read_seqs(bag)
    assert seqs == list(range(n))
    assert bagio.topic_counts(bag) == {'/raw_sample': n, '/other': 1}


def _on_disk(bag):
    """What a SIGKILL would leave: a copy of the directory as it is now (file cut where it ends)."""
    import shutil
    copy = bag.with_name(bag.name + '_killed')
    shutil.copytree(bag, copy)
    return copy


def test_recorder_chunk_rule_bounds_what_a_kill_leaves(tmp_path):
    """A chunk reaches the file once chunk_period of wall time or of receive time has passed."""
    from maglev_analysis import bagtools
    store = bagio.typestore()
    clock = FakeClock()
    bag = tmp_path / 'bag'
    w = SplitBagWriter(bag, store, split_duration=60.0, chunk_period=0.5, clock=clock, fsync=False)
    h = w.add_topic('/raw_sample', RS)
    # wall-time rule: 10 messages, nothing written until 0.5 s of wall time passed
    for k in range(10):
        w.write(h, 10**9 + k * 10**6, _raw_sample(store, k))
        clock.t += 0.04
        w.poll()
    assert w.stats.messages_on_disk == 0
    clock.t += 0.2
    w.poll()
    assert w.stats.messages_on_disk == 10 and w.stats.chunks == 1
    # receive-time rule (the simulated clock runs faster than the wall): 1 ms stamps,
    # no wall time passing: a chunk every 0.5 s of stamps
    for k in range(10, 1510):
        w.write(h, 10**9 + k * 10**6, _raw_sample(store, k))
        w.poll()
    assert w.stats.chunks == 3  # seqs 0-9 (wall time), 10-510, 511-1011 (receive time)
    on_disk = w.stats.messages_on_disk
    assert on_disk == 1012
    killed = _on_disk(bag)
    assert not bagtools.bag_state(killed).complete
    r = bagtools.recover(killed)
    assert r['recovered'][0]['messages'] == on_disk
    seqs, stamps = _read_seqs(killed)
    assert seqs == list(range(on_disk))
    assert (10**9 + 1509 * 10**6) - stamps[-1] < 0.5e9
    w.close()


def test_recorder_bag_valid_before_first_split(tmp_path):
    """metadata.yaml exists from the start: an early kill leaves an empty, valid bag."""
    w = SplitBagWriter(tmp_path / 'early', bagio.typestore())
    w.add_topic('/raw_sample', RS)
    assert bagio.topic_counts(tmp_path / 'early') == {}
    w.write(0, 10**9, _raw_sample(bagio.typestore(), 0))
    assert _check_metadata(tmp_path / 'early')['message_count'] == 0  # not closed yet
    w.close()
    assert _check_metadata(tmp_path / 'early')['message_count'] == 1


def test_recorder_writer_bad_arguments(tmp_path):
    from maglev_model.validation import ParameterError
    with pytest.raises(ParameterError, match=r'chunk_period = 0\.0: expected a finite value > 0\.0'):
        SplitBagWriter(tmp_path / 'a', bagio.typestore(), chunk_period=0.0)
    with pytest.raises(ParameterError, match=r'split_duration = -1\.0'):
        SplitBagWriter(tmp_path / 'b', bagio.typestore(), split_duration=-1.0)
    assert not (tmp_path / 'a').exists() and not (tmp_path / 'b').exists()


def test_recorder_help_and_bad_parameter(repo_root, ros_env, tmp_path):
    exe = repo_root / 'install/maglev_analysis/lib/maglev_analysis/recorder'
    out = subprocess.run([exe, '--help'], env=ros_env, capture_output=True, text=True, timeout=30)
    assert out.returncode == 0
    for name in ('topics', 'split_size', 'split_duration', 'chunk_period', 'queue_size'):
        assert name in out.stdout
    out = subprocess.run(_recorder_cmd(repo_root, tmp_path, 'x', 'chunk_period:=20.0'),
                         env=_graph_env(ros_env, 91), capture_output=True, text=True, timeout=30)
    assert out.returncode == 1
    assert 'chunk_period' in out.stderr and '20' in out.stderr, out.stderr
    assert not (tmp_path / 'x').exists()
    (tmp_path / 'exists').mkdir()
    out = subprocess.run(_recorder_cmd(repo_root, tmp_path, 'exists'), env=_graph_env(ros_env, 91),
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 1 and 'bag_name' in out.stderr, out.stderr


def test_recorder_refuses_an_unknown_executor_before_it_opens_a_bag(repo_root, ros_env, tmp_path):
    """The graph's executor switch is checked before the node is built: a bad value names
    the variable, the value and the choices, and leaves no bag directory behind."""
    env = {**_graph_env(ros_env, 91), 'MAGLEV_EXECUTOR': 'eventz'}
    out = subprocess.run(_recorder_cmd(repo_root, tmp_path, 'x'), env=env, capture_output=True,
                         text=True, timeout=30)
    assert out.returncode == 1
    assert "MAGLEV_EXECUTOR: executor = 'eventz': expected one of" in out.stderr, out.stderr
    assert not (tmp_path / 'x').exists()


def test_recorder_config_mirrors_specs(config_dir):
    from maglev_analysis.recorder_node import SPECS
    params = yaml.safe_load((config_dir / 'recorder.yaml').read_text())['/**']['ros__parameters']
    assert set(params) == {s.name for s in SPECS}
    for s in SPECS:
        assert type(params[s.name]) is type(s.default), s.name
        assert s.reason_to_reject(params[s.name]) is None


# ----------------------------------------------------------------------------
# graph


def _run_publisher(ros_process, env, n, rate, ntopics=1):
    return ros_process([sys.executable, '-c', PUBLISHER, str(n), str(rate), str(ntopics)], env=env)


def _wait_exit(proc, timeout):
    deadline = time.monotonic() + timeout
    while proc.returncode is None and time.monotonic() < deadline:
        time.sleep(0.05)
    return proc.returncode


@pytest.mark.graph
def test_recorder_graph_1khz_counts_sigint(repo_root, ros_env, ros_process, tmp_path):
    env = _graph_env(ros_env, 92)
    n = 3000
    rec = ros_process(_recorder_cmd(repo_root, tmp_path, 'run'), env=env)
    assert rec.wait_for_output('recording', timeout=60), rec.output()
    pub = _run_publisher(ros_process, env, n, 1000.0)
    assert _wait_exit(pub, 30) == 0, pub.output()
    time.sleep(0.5)
    os.killpg(rec.pgid, signal.SIGINT)
    assert _wait_exit(rec, 20) == 0, rec.output()
    assert '0 dropped' in rec.output() and 'bag closed' in rec.output(), rec.output()
    bag = tmp_path / 'run'
    info = _check_metadata(bag)
    counts = {t['topic_metadata']['name']: t['message_count'] for t in info['topics_with_message_count']}
    assert counts['/raw_sample'] == n
    hashes = {t['topic_metadata']['name']: t['topic_metadata']['type_description_hash']
              for t in info['topics_with_message_count']}
    assert hashes['/raw_sample'] == _rosidl_hash(repo_root, 'RawSample')
    seqs, _ = _read_seqs(bag)
    assert seqs == list(range(n))
    # the recorder's own diagnostics (recorded too) report zero drops
    drops = []
    for _t, _s, msg in bagio.read_messages(bag, ['/diagnostics']):
        for st in msg.status:
            if st.name.endswith('recorder'):
                drops.append(int({kv.key: kv.value for kv in st.values}['dropped']))
    assert drops and max(drops) == 0


@pytest.mark.graph
@pytest.mark.slow
def test_recorder_graph_four_topics_1khz_zero_drops(repo_root, ros_env, ros_process, tmp_path):
    env = _graph_env(ros_env, 94)
    n = 5000
    rec = ros_process(_recorder_cmd(repo_root, tmp_path, 'multi'), env=env)
    assert rec.wait_for_output('recording', timeout=60), rec.output()
    pub = _run_publisher(ros_process, env, n, 1000.0, ntopics=4)
    assert _wait_exit(pub, 40) == 0, pub.output()
    time.sleep(0.5)
    os.killpg(rec.pgid, signal.SIGINT)
    assert _wait_exit(rec, 20) == 0, rec.output()
    counts = bagio.topic_counts(tmp_path / 'multi')
    report = {}
    for line in rec.output().splitlines():
        m = re.match(r'recorder: (\S+): (\d+) received, (\d+) dropped, (\d+) lost upstream', line)
        if m:
            report[m.group(1)] = tuple(int(v) for v in m.groups()[1:])
    for topic in ('/raw_sample', '/ground_truth', '/state_estimate', '/actuator_command'):
        received, dropped, lost = report[topic]
        assert dropped == 0, (topic, report)  # the recorder itself never drops
        assert counts[topic] == received, (topic, counts, report)
        # everything published is in the bag, or was lost before the recorder (a starved
        # machine: the publishers keep 10 samples) and then counted from the seq gaps
        assert received + lost == n or counts[topic] == n, (topic, counts, report)
        if lost:
            warnings.warn(f'{topic}: {lost} messages lost upstream of the recorder (machine load)')


def _publisher_times(output):
    """(index, wall time) of the publisher's progress lines."""
    rows = []
    for line in output.splitlines():
        if line.startswith('sent '):
            _, k, t = line.split()
            rows.append((int(k), float(t)))
    return rows


@pytest.mark.graph
def test_recorder_graph_sigterm_keeps_everything(repo_root, ros_env, ros_process, tmp_path):
    env = _graph_env(ros_env, 95)
    rec = ros_process(_recorder_cmd(repo_root, tmp_path, 'term', "topics:=['raw_sample']"), env=env)
    assert rec.wait_for_output('recording', timeout=60), rec.output()
    pub = _run_publisher(ros_process, env, 20000, 1000.0)
    assert pub.wait_for_output('sent 2500', timeout=30), pub.output()
    os.killpg(rec.pgid, signal.SIGTERM)
    t_signal = time.time()
    assert _wait_exit(rec, 20) == 0, rec.output()
    bag = tmp_path / 'term'
    _check_metadata(bag)
    seqs, stamps = _read_seqs(bag)
    assert seqs == list(range(len(seqs)))
    # everything received up to the signal is in the bag
    assert stamps[-1] / 1e9 > t_signal - 0.05
    assert len(seqs) >= 2500


@pytest.mark.graph
def test_recorder_graph_sigkill_loses_at_most_one_second_after_recover(repo_root, ros_env, ros_process,
                                                                         tmp_path):
    """SIGKILL mid-file, ./maglev bag recover: every message older than 1 s before the kill is there."""
    env = _graph_env(ros_env, 96)
    rec = ros_process(_recorder_cmd(repo_root, tmp_path, 'kill', "topics:=['raw_sample']"), env=env)
    assert rec.wait_for_output('recording', timeout=60), rec.output()
    pub = _run_publisher(ros_process, env, 20000, 1000.0)
    assert pub.wait_for_output('sent 3300', timeout=30), pub.output()
    os.killpg(rec.pgid, signal.SIGKILL)
    t_kill = time.time()
    _wait_exit(rec, 10)
    bag = tmp_path / 'kill'
    assert _check_metadata(bag)['message_count'] == 0  # the one file was never closed
    before = {p.name: p.read_bytes() for p in bag.iterdir()}
    out = subprocess.run([repo_root / 'maglev', 'analyze', bag], capture_output=True, text=True,
                         timeout=300, env=ros_env)
    assert out.returncode == 2 and f'./maglev bag recover {bag}' in out.stderr, out.stderr
    assert 'Traceback' not in out.stderr
    out = subprocess.run([repo_root / 'maglev', 'bag', 'recover', bag], capture_output=True, text=True,
                         timeout=300, env=ros_env)
    assert out.returncode == 0, out.stderr
    assert 'kill_0.mcap' in out.stdout and 'lost: the last' in out.stdout, out.stdout
    for name, data in before.items():  # the originals untouched, the old metadata kept
        assert (bag / (name + '.orig' if name == 'metadata.yaml' else name)).read_bytes() == data, name
    seqs, stamps = _read_seqs(bag)
    assert seqs == list(range(len(seqs)))  # nothing missing before the last chunk
    lost = t_kill - stamps[-1] / 1e9
    print(f'SIGKILL: the newest recovered message {lost:.3f} s older than the kill')
    assert lost <= 1.0, lost
    # against the publisher's own record: every seq it sent more than 1 s before the kill
    sent = [k for k, t in _publisher_times(pub.output()) if t <= t_kill - 1.0]
    assert sent and seqs[-1] >= max(sent), (max(sent), seqs[-1])


@pytest.mark.graph
def test_recorder_graph_splits_by_duration(repo_root, ros_env, ros_process, tmp_path):
    """split_duration 5 s over 12 s of 1 kHz: three files, every message in the bag, none dropped."""
    env = _graph_env(ros_env, 97)
    n = 12000
    rec = ros_process(_recorder_cmd(repo_root, tmp_path, 'split', "topics:=['raw_sample']",
                                    'split_duration:=5.0'), env=env)
    assert rec.wait_for_output('recording', timeout=60), rec.output()
    pub = _run_publisher(ros_process, env, n, 1000.0)
    assert _wait_exit(pub, 60) == 0, pub.output()
    time.sleep(0.5)
    os.killpg(rec.pgid, signal.SIGINT)
    assert _wait_exit(rec, 20) == 0, rec.output()
    assert ' 0 dropped' in rec.output(), rec.output()
    bag = tmp_path / 'split'
    info = _check_metadata(bag)
    assert info['relative_file_paths'] == ['split_0.mcap', 'split_1.mcap', 'split_2.mcap']
    spans = [f['duration']['nanoseconds'] / 1e9 for f in info['files']]
    assert all(5.0 <= d < 5.5 for d in spans[:2]) and spans[2] < 2.5, spans
    seqs, _ = _read_seqs(bag)
    assert seqs == list(range(n))
