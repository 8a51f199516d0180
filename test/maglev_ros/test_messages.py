"""maglev_ros.messages: a per-sample message filled in place and published again."""

from __future__ import annotations

import numpy as np


def _rig_sample(seq: int, flags: int = 0):
    from maglev_sim.rig import Sample

    k = float(seq)
    return Sample(seq=seq, t=1e-3 * k, period=1e-3, current=0.9 + 1e-3 * k,
                  hall=np.array([1.0, 2.0, 3.0, 4.0]) + k, slider_position=np.array([0.1, -0.2]) * k,
                  slider_velocity=np.array([0.01, 0.02]) * k, coil_voltage=3.0 + k,
                  slider_command=np.array([-0.5, 0.5]) * k, enabled=bool(seq % 2), flags=flags)


def _assert_carries(msg, sample, flags: int) -> None:
    assert msg.seq == sample.seq
    assert (msg.period, msg.current, msg.coil_voltage) == (sample.period, sample.current,
                                                           sample.coil_voltage)
    for name in ("hall", "slider_position", "slider_velocity", "slider_command"):
        np.testing.assert_array_equal(getattr(msg, name), getattr(sample, name), err_msg=name)
    assert msg.enabled == sample.enabled
    assert msg.flags == sample.flags | flags


def test_fill_raw_sample_copies_every_field_and_adds_the_flags():
    from maglev_msgs.msg import RawSample
    from maglev_ros.messages import fill_raw_sample

    msg = RawSample()
    sample = _rig_sample(7, flags=RawSample.FLAG_ON_SUPPORT)
    assert fill_raw_sample(msg, sample, RawSample.FLAG_LATE_COMMAND) is msg
    _assert_carries(msg, sample, RawSample.FLAG_LATE_COMMAND)
    assert msg.flags == RawSample.FLAG_ON_SUPPORT | RawSample.FLAG_LATE_COMMAND


def test_a_message_filled_again_after_publish_does_not_change_what_was_sent(ros_env):
    """rclpy converts the message during ``publish``: the reader gets each fill as it was
    when published, although the publisher filled the same instance again at once."""
    import rclpy
    from maglev_msgs.msg import RawSample
    from maglev_ros.messages import fill_raw_sample
    from maglev_ros.qos import CONTROL, CONTROL_PUB
    from rclpy.executors import SingleThreadedExecutor

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        pub_node = rclpy.create_node("reuse_pub", namespace="/reuse", context=ctx)
        sub_node = rclpy.create_node("reuse_sub", namespace="/reuse", context=ctx)
        got = []
        sub_node.create_subscription(RawSample, "raw_sample", got.append, CONTROL)
        pub = pub_node.create_publisher(RawSample, "raw_sample", CONTROL_PUB)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(sub_node)
        for _ in range(200):
            if pub.get_subscription_count():
                break
            executor.spin_once(timeout_sec=0.02)
        assert pub.get_subscription_count() == 1
        msg = RawSample()
        samples = [_rig_sample(k) for k in range(1, 6)]
        for s in samples:                  # one instance, filled again right after each publish
            msg.header.stamp.sec = s.seq
            pub.publish(fill_raw_sample(msg, s))
        for _ in range(500):
            if len(got) == len(samples):
                break
            executor.spin_once(timeout_sec=0.02)
        assert [m.seq for m in got] == [s.seq for s in samples]
        for m, s in zip(got, samples):
            assert m.header.stamp.sec == s.seq
            _assert_carries(m, s, 0)
        executor.shutdown()
        pub_node.destroy_node()
        sub_node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
