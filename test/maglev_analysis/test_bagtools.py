"""Bag recovery, info and merge (maglev_analysis.bagtools) on real MCAP files.

The bags are written by the recorder's own writer (SplitBagWriter); files are
cut at byte offsets taken from their own chunk index (inside a chunk, at a
chunk boundary, inside the summary, inside the header), recovered and read
back with rosbags; merged files are read back with the mcap library's reader
(and its ROS 2 decoder) and with rosbags.
"""

import shutil
import subprocess

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from maglev_analysis import bagio, bagtools
from maglev_analysis.bagwriter import SplitBagWriter

RS = 'maglev_msgs/msg/RawSample'
GT = 'maglev_msgs/msg/GroundTruth'
DIAG = 'diagnostic_msgs/msg/DiagnosticArray'


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _raw(store, k):
    T = store.types
    msg = T[RS](header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=k // 1000, nanosec=0),
                                                  frame_id='magnet'),
                seq=k, period=1e-3, current=0.7 + 1e-6 * k, hall=np.full(4, 1.25),
                slider_position=np.zeros(2), slider_velocity=np.zeros(2), coil_voltage=3.5,
                slider_command=np.zeros(2), enabled=True, flags=0)
    return store.serialize_cdr(msg, RS)


def _truth(store, k):
    T = store.types
    msg = T[GT](header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=k // 1000, nanosec=0),
                                                 frame_id='magnet'),
                seq=k, state=np.linspace(0.0, 1.0, 11) * k, disturbance_force=np.zeros(3),
                hall_drift=np.zeros(4), resistance=4.2, pole_contact=False, on_support=False)
    return store.serialize_cdr(msg, GT)


def _diag(store, received, dropped, gaps):
    T = store.types
    kv = T['diagnostic_msgs/msg/KeyValue']
    values = [kv(key='received', value=str(received)), kv(key='written', value=str(received - dropped)),
              kv(key='dropped', value=str(dropped)), kv(key='middleware_gaps', value=str(gaps)),
              kv(key='topic /raw_sample', value=f'received={received} dropped={dropped} gaps={gaps}')]
    st = T['diagnostic_msgs/msg/DiagnosticStatus'](level=0, name='/recorder: recorder', message='',
                                                   hardware_id='', values=values)
    msg = T[DIAG](header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=0, nanosec=0),
                                                   frame_id=''), status=[st])
    return store.serialize_cdr(msg, DIAG)


def write_bag(path, n=6000, split_duration=0.0, close=True):
    """RawSample and GroundTruth at 1 kHz of receive time (1 ms apart), a recorder status each 1000.

    The writer's clock advances 1 ms per sample too, so chunks are written every 0.1 s.
    """
    store = bagio.typestore()
    clock = FakeClock()
    w = SplitBagWriter(path, store, split_duration=split_duration, chunk_period=0.1, clock=clock,
                       fsync=False)
    hr, hg, hd = w.add_topic('/raw_sample', RS), w.add_topic('/ground_truth', GT), w.add_topic('/diagnostics', DIAG)
    for k in range(n):
        stamp = 10**9 + k * 10**6
        w.write(hr, stamp, _raw(store, k))
        w.write(hg, stamp, _truth(store, k))
        if k % 1000 == 999:
            w.write(hd, stamp, _diag(store, 2 * (k + 1), 0, 3))
        clock.t += 1e-3
        w.poll()
    if close:
        w.custom_data['maglev.recorder.received'] = str(2 * n)
        w.custom_data['maglev.recorder.dropped'] = '0'
        w.custom_data['maglev.recorder.middleware_gaps'] = '3'
        w.close()
    return w


def _seqs(bag, topic='/raw_sample'):
    return [int(m.seq) for _t, _s, m in bagio.read_messages(bag, [topic])]


def _chunk_ends(path):
    """(end offset, last log time) of every chunk of a complete file, and where its data ends."""
    with open(path, 'rb') as fh:
        s = make_reader(fh).get_summary()
    return [(c.chunk_start_offset, c.chunk_start_offset + c.chunk_length, c.message_end_time)
            for c in sorted(s.chunk_indexes, key=lambda c: c.chunk_start_offset)]


def _cut_copy(src, dst, name, size, listed=True):
    shutil.copytree(src, dst)
    data = (src / name).read_bytes()
    (dst / name).write_bytes(data[:size])
    if not listed:  # what a SIGKILL leaves: the open file is not in metadata.yaml yet
        meta = yaml.safe_load((dst / 'metadata.yaml').read_text())
        info = meta['rosbag2_bagfile_information']
        info['relative_file_paths'].remove(name)
        info['files'] = [f for f in info['files'] if f['path'] != name]
        (dst / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    return {p.name: p.read_bytes() for p in dst.iterdir()}


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('bags') / 'run'
    write_bag(path, n=6000, split_duration=2.0)
    return path


def test_bagtools_complete_bag_state_and_info(bag):
    state = bagtools.bag_state(bag)
    assert state.complete and not state.cut and state.problems() == []
    assert [f.path.name for f in state.files] == ['run_0.mcap', 'run_1.mcap', 'run_2.mcap']
    info = bagtools.bag_info(bag)
    assert info['topics'] == {'/raw_sample': {'type': RS, 'count': 6000},
                              '/ground_truth': {'type': GT, 'count': 6000},
                              '/diagnostics': {'type': DIAG, 'count': 6}}
    assert info['message_count'] == 12006
    assert info['start_ns'] == 10**9 and info['end_ns'] == 10**9 + 5999 * 10**6
    assert info['duration_s'] == pytest.approx(5.999, abs=1e-12)
    assert info['recorder']['dropped'] == 0 and info['recorder']['middleware_gaps'] == 3
    assert 'metadata.yaml' in info['recorder']['source']
    r = bagtools.recover(bag)
    assert not r['changed'] and not (bag / 'metadata.yaml.orig').exists()


@pytest.mark.parametrize('where', ['inside chunk', 'chunk boundary', 'inside summary', 'inside header',
                                   'one byte short'])
@pytest.mark.parametrize('listed', [False, True])
def test_bagtools_recover_truncated_file(bag, tmp_path, where, listed):
    """Cut the last file: exactly the messages of its complete chunks come back, in order."""
    name = 'run_2.mcap'
    size = (bag / name).stat().st_size
    chunks = _chunk_ends(bag / name)
    assert len(chunks) >= 10  # chunks every 0.1 s of a 2 s file
    data_end = chunks[-1][1]
    k = len(chunks) // 2
    cut, last_ns, lost = {  # lost: bytes after the last complete record
        'inside chunk': ((chunks[k][0] + chunks[k][1]) // 2, chunks[k - 1][2], 'start'),
        'chunk boundary': (chunks[k][1], chunks[k][2], 0),
        'inside summary': ((data_end + size) // 2, chunks[-1][2], 'summary'),
        'inside header': (12, None, 12),
        'one byte short': (size - 1, chunks[-1][2], 7),  # the footer is whole, its magic cut
    }[where]
    if lost == 'start':
        lost = cut - chunks[k][0]  # the chunk cut, from its first byte
    cut_bag = tmp_path / 'cut'
    before = _cut_copy(bag, cut_bag, name, cut, listed=listed)
    state = bagtools.bag_state(cut_bag)
    assert not state.complete and [f.path.name for f in state.cut] == [name]
    r = bagtools.recover(cut_bag)
    # the originals untouched; the previous metadata kept
    for fname, content in before.items():
        assert (cut_bag / (fname + '.orig' if fname == 'metadata.yaml' else fname)).read_bytes() == content
    (rec,) = r['recovered']
    assert rec['original'] == name and rec['output'] == 'run_2.recovered.mcap'
    start = next(f['starting_time']['nanoseconds_since_epoch'] for f in yaml.safe_load(
        (bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']['files'] if f['path'] == name)
    n_before = (start - 10**9) // 10**6  # samples in files 0 and 1
    expected = n_before + (0 if last_ns is None else (last_ns - start) // 10**6 + 1)
    seqs = _seqs(cut_bag)
    assert seqs == list(range(expected))
    assert _seqs(cut_bag, '/ground_truth') == list(range(expected))
    assert rec['per_topic'].get('/raw_sample', 0) == expected - n_before
    if lost == 'summary':
        assert 0 < rec['lost_bytes'] < size - data_end
    else:
        assert rec['lost_bytes'] == lost
    meta = yaml.safe_load((cut_bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['relative_file_paths'] == ['run_0.mcap', 'run_1.mcap', 'run_2.recovered.mcap']
    counts = {t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']}
    assert counts['/raw_sample'] == expected and counts['/ground_truth'] == expected
    assert meta['message_count'] == sum(counts.values())
    assert bagio.topic_counts(cut_bag)['/raw_sample'] == expected  # rosbags reads the rebuilt bag
    assert bagtools.bag_state(cut_bag).complete
    with open(cut_bag / 'run_2.recovered.mcap', 'rb') as fh:  # one channel per topic
        channels = make_reader(fh).get_summary().channels.values()
    assert len(channels) == len({c.topic for c in channels}) == (3 if last_ns is not None else 0)
    assert not bagtools.recover(cut_bag)['changed']  # a second run has nothing to do


def test_bagtools_recover_what_the_writer_left_open(tmp_path):
    """The open file of a writer that never closed (as after SIGKILL): its written chunks come back."""
    bag = tmp_path / 'open'
    w = write_bag(bag, n=2500, split_duration=1.0, close=False)
    on_disk = w.stats.messages_on_disk  # written as chunks, handed to the OS
    state = bagtools.bag_state(bag)
    assert [f.path.name for f in state.cut] == ['open_2.mcap'] and not state.cut[0].listed
    info = bagtools.bag_info(bag)  # counts of the closed files, counters from the diagnostics
    assert not info['complete'] and info['topics']['/raw_sample']['count'] == 2002  # seqs 0-2001
    assert info['recorder']['received'] == 4000 and info['recorder']['middleware_gaps'] == 3
    assert info['recorder']['topics']['/raw_sample'] == {'received': 4000, 'dropped': 0, 'gaps': 3}
    r = bagtools.recover(bag)
    assert r['message_count'] == on_disk
    seqs = _seqs(bag)
    assert seqs == list(range(len(seqs)))
    assert 2500 - len(seqs) <= 101  # chunks every 0.1 s: at most the last 100 samples (+ rounding)


def _mcap_messages(path):
    """(topic, log_time, data, decoded) of a file with the mcap reader and its ROS 2 decoder."""
    out = []
    with open(path, 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, msg, decoded in reader.iter_decoded_messages(log_time_order=True):
            out.append((channel.topic, msg.log_time, bytes(msg.data), decoded))
    return out


def test_bagtools_merge_reads_back_with_mcap_and_rosbags(bag, tmp_path):
    out = tmp_path / 'merged.mcap'
    r = bagtools.merge(bag, out)
    assert r['message_count'] == 12006 and r['files'] == 3
    # the mcap library's own reader: one schema per type, ros2msg as rosbags generates it
    with open(out, 'rb') as fh:
        summary = make_reader(fh).get_summary()
    store = bagio.typestore()
    assert {s.name: (s.encoding, s.data.decode()) for s in summary.schemas.values()} == {
        t: ('ros2msg', store.generate_msgdef(t, ros_version=2)[0]) for t in (RS, GT, DIAG)}
    assert sorted(c.topic for c in summary.channels.values()) == ['/diagnostics', '/ground_truth', '/raw_sample']
    assert summary.statistics.message_count == 12006
    merged = _mcap_messages(out)
    original = [(t, s, bytes(d)) for t, s, d in bagio.read_messages(bag, raw=True)]
    assert sorted((t, s, d) for t, s, d, _m in merged) == sorted(original)
    assert [s for _t, s, _d, _m in merged] == sorted(s for _t, s, _d in original)
    seq = [int(m.seq) for t, _s, _d, m in merged if t == '/raw_sample']
    assert seq == list(range(6000))
    cur = [m.current for t, _s, _d, m in merged if t == '/raw_sample']
    assert cur == pytest.approx(0.7 + 1e-6 * np.arange(6000), abs=0)
    # rosbags reads the single file
    counts = bagio.topic_counts(out)
    assert counts == {'/raw_sample': 6000, '/ground_truth': 6000, '/diagnostics': 6}
    truth = [m for _t, _s, m in bagio.read_messages(out, ['/ground_truth'])]
    assert [int(m.seq) for m in truth] == list(range(6000))
    assert truth[1234].state == pytest.approx(np.linspace(0.0, 1.0, 11) * 1234, abs=0)
    with pytest.raises(FileExistsError):
        bagtools.merge(bag, out)


def test_bagtools_merge_refuses_a_cut_bag(bag, tmp_path):
    cut = tmp_path / 'cut'
    _cut_copy(bag, cut, 'run_2.mcap', 5000, listed=False)
    with pytest.raises(bagtools.BagNeedsRecovery, match=r'./maglev bag recover .*cut'):
        bagtools.merge(cut, tmp_path / 'm.mcap')
    assert not (tmp_path / 'm.mcap').exists()
    from maglev_analysis.report import analyze
    with pytest.raises(bagtools.BagNeedsRecovery, match=r'run_2.mcap: cut short .*Run `./maglev bag recover'):
        analyze(cut)


def test_bagtools_cli(bag, tmp_path, repo_root, ros_env):
    cut = tmp_path / 'cut'
    _cut_copy(bag, cut, 'run_2.mcap', 9000, listed=False)

    def run(*args):
        return subprocess.run([repo_root / 'maglev', 'bag', *map(str, args)], capture_output=True,
                              text=True, timeout=300, env=ros_env)

    out = run('info', cut)
    assert out.returncode == 1 and 'NEEDS RECOVERY' in out.stdout and f'./maglev bag recover {cut}' in out.stdout
    out = run('merge', cut, tmp_path / 'm.mcap')
    assert out.returncode == 2 and 'bag recover' in out.stderr
    out = run('recover', cut)
    assert out.returncode == 0 and 'run_2.recovered.mcap' in out.stdout and 'lost: the last' in out.stdout
    out = run('info', cut, '--json')
    assert out.returncode == 0
    out = run('merge', cut, tmp_path / 'm.txt')
    assert out.returncode == 2 and 'output' in out.stderr and '.mcap' in out.stderr
    out = run('info', tmp_path / 'nothing')
    assert out.returncode == 2 and 'nothing' in out.stderr
    out = run('frobnicate', cut)
    assert out.returncode == 2
