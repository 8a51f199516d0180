"""Bulk CDR decoding (``maglev_analysis.bagcolumns``) against rosbags' deserialisation."""

import warnings

import numpy as np
import pytest
from rosbags.interfaces import Nodetype

from maglev_analysis import bagcolumns as BC
from maglev_analysis import bagio
from maglev_analysis.bagwriter import SplitBagWriter


def numeric_fields(store, msgtype, prefix=""):
    """Every primitive and fixed array of primitives of a type (not in a string or sequence)."""
    out = []
    for name, desc in store.get_msgdef(msgtype).fields:
        path = f"{prefix}.{name}" if prefix else name
        if desc[0] == Nodetype.NAME:
            out += numeric_fields(store, desc[1], path)
        elif desc[0] == Nodetype.BASE and desc[1][0] != "string":
            out.append(path)
        elif desc[0] == Nodetype.ARRAY and desc[1][0][0] == Nodetype.BASE and desc[1][0][1][0] != "string":
            out.append(path)
    return out


def attr(msg, path):
    for part in path.split("."):
        msg = getattr(msg, part)
    return msg


def assert_equal_to_rosbags(store, msgtype, datas, columns):
    """Each column equals the field of every message deserialised by rosbags."""
    msgs = [store.deserialize_cdr(d, msgtype) for d in datas]
    assert columns, msgtype
    for name, col in columns.items():
        want = np.asarray([attr(m, name) for m in msgs])
        assert col.shape == want.shape, (msgtype, name)
        np.testing.assert_array_equal(col, want, err_msg=f"{msgtype}.{name}")


def _status(T, mode_name, law, faults, seq):
    f64 = lambda v: np.asarray(v, dtype=np.float64)  # noqa: E731
    return T["maglev_msgs/msg/ControllerStatus"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=seq // 1000, nanosec=seq % 1000 * 10**6),
                                        frame_id="magnet"),
        seq=seq, mode=seq % 6, mode_name=mode_name, levitation_law=law, servo_law="two_dof",
        move_active=bool(seq % 2), move_id=seq // 7, tracking_error=f64([1e-4 * seq, -2e-5]),
        slider_reference=f64([0.25, 1.0 / (seq + 1)]), gap_reference=-1e-4 * seq, voltage_saturated=seq % 3 == 0,
        current_limited=False, integrator_clamped=True, faults=faults, late_estimates=seq * 3)


def test_layouts_of_variable_messages_equal_rosbags():
    """Strings and sequences: one layout per set of lengths, and a layout refuses a message of
    the same size whose lengths differ (the fields behind would be shifted)."""
    store = bagio.typestore()
    T = store.types
    kind = "maglev_msgs/msg/ControllerStatus"
    msgs = [_status(T, "IDLE", "lqg_lqg", [], 1), _status(T, "LEVITATE", "gap_integral", ["x", "coil hot"], 22),
            # the same size as the first, but its levitation_law 4 bytes further on
            _status(T, "IDLEIDLE", "lqg", [], 3),
            _status(T, "LIFTOFF", "lqi", ["stuck hall 2"], 40)]
    datas = [bytes(store.serialize_cdr(m, kind)) for m in msgs]
    assert len(datas[0]) == len(datas[2])
    first = BC.cdr_layout(store, kind, datas[0])
    third = BC.cdr_layout(store, kind, datas[2])
    assert first.dtype.fields["levitation_law.len"][1] + 4 == third.dtype.fields["levitation_law.len"][1]
    rows = np.frombuffer(datas[0] + datas[2], np.uint8).reshape(2, -1)
    assert first.matches(rows).tolist() == [True, False]
    fields = numeric_fields(store, kind)
    for data in datas:
        layout = BC.cdr_layout(store, kind, data)
        got = BC.decode(layout, np.frombuffer(data, np.uint8).reshape(1, -1), fields)
        assert_equal_to_rosbags(store, kind, [data], got)
    # a sequence of messages holding strings and sequences: DiagnosticArray
    D = T["diagnostic_msgs/msg/DiagnosticArray"]
    S = T["diagnostic_msgs/msg/DiagnosticStatus"]
    KV = T["diagnostic_msgs/msg/KeyValue"]
    arr = D(header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=5, nanosec=7), frame_id=""),
            status=[S(level=1, name="rig: recorder", message="ok", hardware_id="h",
                      values=[KV(key="dropped", value="0"), KV(key="received", value="12")]),
                    S(level=2, name="sim", message="", hardware_id="", values=[])])
    data = bytes(store.serialize_cdr(arr, "diagnostic_msgs/msg/DiagnosticArray"))
    layout = BC.cdr_layout(store, "diagnostic_msgs/msg/DiagnosticArray", data)
    assert ("status.size", 2) in layout.checks and ("status[0].values.size", 2) in layout.checks
    view = np.frombuffer(data, np.uint8).reshape(1, -1).view(layout.dtype)[0]
    assert view["status[1].level"] == 2 and view["status[0].values[1].value"][0] == b"12"
    assert view["header.stamp.nanosec"][0] == 7
    with pytest.raises(BC.LayoutError, match="only little-endian CDR"):
        BC.cdr_layout(store, kind, b"\x00\x00\x00\x00" + datas[0][4:])
    with pytest.raises(BC.LayoutError):
        BC.cdr_layout(store, kind, datas[0][:-8])  # cut short


def _synthetic_bag(path, store):
    """Three files of several chunks; ties of receive time inside and across chunks;
    controller status with changing strings; a topic that is only ever raw."""
    T = store.types
    clock = [0.0]
    w = SplitBagWriter(path, store, fsync=False, clock=lambda: clock[0])
    hs = w.add_topic("/rig/controller_status", "maglev_msgs/msg/ControllerStatus")
    hr = w.add_topic("/rig/raw_sample", "maglev_msgs/msg/RawSample")
    hd = w.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
    sent = {"/rig/controller_status": [], "/rig/raw_sample": [], "/diagnostics": []}
    f64 = lambda v: np.asarray(v, dtype=np.float64)  # noqa: E731
    t = 1_700_000_000_000_000_000
    for k in range(900):
        if k % 5 == 0:
            t += 1_000_000  # else several messages share one receive time
        names = ("IDLE", "LIFTOFF", "LEVITATE")[k // 300]
        st = bytes(store.serialize_cdr(_status(T, names, "lqg", ["fault"] * (k % 3), k), "maglev_msgs/msg/ControllerStatus"))
        raw = T["maglev_msgs/msg/RawSample"](
            header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=k, nanosec=k * 999),
                                            frame_id="magnet"),
            seq=k, period=1e-3, current=0.7 + 1e-6 * k, hall=f64([1.25, -k, np.nan, np.inf]),
            slider_position=f64([k * 1e-5, 0.0]), slider_velocity=f64([0.1, -0.2]), coil_voltage=3.5 - k,
            slider_command=f64([1.0, 2.0]), enabled=bool(k % 4), flags=k % 32)
        rb = bytes(store.serialize_cdr(raw, "maglev_msgs/msg/RawSample"))
        w.write(hs, t, st)
        w.write(hr, t - (k % 2) * 1_000_000, rb)  # one topic out of receive order
        sent["/rig/controller_status"].append(st)
        sent["/rig/raw_sample"].append(rb)
        if k % 100 == 0:
            d = T["diagnostic_msgs/msg/DiagnosticArray"](
                header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=k, nanosec=0),
                                                frame_id=""), status=[])
            db = bytes(store.serialize_cdr(d, "diagnostic_msgs/msg/DiagnosticArray"))
            w.write(hd, t, db)
            sent["/diagnostics"].append(db)
        if k % 37 == 36:
            clock[0] += 1.0
            w.poll()  # ends the chunk
        if k in (300, 650):
            w.rotate()
    w.close()
    return sent


def test_read_columns_equals_rosbags_order_and_values(tmp_path):
    store = bagio.typestore()
    bag = tmp_path / "bag"
    _synthetic_bag(bag, store)
    kinds = {"/rig/controller_status": "maglev_msgs/msg/ControllerStatus", "/rig/raw_sample": "maglev_msgs/msg/RawSample"}
    topics = {t: numeric_fields(store, k) for t, k in kinds.items()}
    topics["/diagnostics"] = None
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the bulk path itself, no fallback to rosbags
        got = BC.read_columns(bag, topics, store)
    ref = BC.read_columns(bag, topics, store, reader="rosbags")
    for topic in topics:
        want = [(s, bytes(d)) for tp, s, d in bagio.read_messages(bag, [topic], store=store, raw=True)]
        assert len(want) == len(got[topic]) == len(ref[topic]) > 0, topic
        assert got[topic].log_time.tolist() == [s for s, _ in want] == ref[topic].log_time.tolist()
        if topics[topic] is None:
            assert got[topic].data == [d for _, d in want]
            continue
        assert_equal_to_rosbags(store, kinds[topic], [d for _, d in want], got[topic].fields)
        for name, col in ref[topic].fields.items():
            np.testing.assert_array_equal(got[topic].fields[name], col)
    # only what is asked for; an absent topic is empty
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        one = BC.read_columns(bag, {"/rig/raw_sample": ["seq"], "/nothing": ["seq"]}, store)
    assert list(one["/rig/raw_sample"].fields) == ["seq"] and len(one["/nothing"]) == 0
    with pytest.raises(ValueError, match="reader = 'sqlite': expected one of 'mcap', 'rosbags'"):
        BC.read_columns(bag, topics, store, reader="sqlite")


@pytest.mark.graph
@pytest.mark.slow
@pytest.mark.timeout(1500)
def test_bulk_decoding_equals_rosbags_on_demo_bag(demo_bag):
    """Every topic of a real bag (the demo's, recorded by the recorder from the graph):
    every numeric field decoded in bulk equals rosbags' deserialisation, message for message."""
    store = bagio.typestore()
    bag, _ = demo_bag
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        kinds = {c.topic: c.msgtype for c in reader.connections}
    topics = {t: (None if t.endswith("/diagnostics") or t == "/rosout" else numeric_fields(store, k))
              for t, k in kinds.items()}
    assert {"raw_sample", "ground_truth", "state_estimate", "actuator_command", "controller_status",
            "move_progress"} <= {t.rsplit("/", 1)[-1] for t, f in topics.items() if f}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the bulk path itself, no fallback to rosbags
        got = BC.read_columns(bag, topics, store)
    for topic, fields in topics.items():
        want = [(s, bytes(d)) for _, s, d in bagio.read_messages(bag, [topic], store=store, raw=True)]
        assert got[topic].log_time.tolist() == [s for s, _ in want], topic
        if fields is None:
            assert got[topic].data == [d for _, d in want]
        else:
            assert_equal_to_rosbags(store, kinds[topic], [d for _, d in want], got[topic].fields)
