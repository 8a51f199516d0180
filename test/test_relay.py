"""maglev_ros.relay: another process makes the DDS writes, with real rclpy nodes and processes."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

pytestmark = pytest.mark.graph


@pytest.fixture
def ros(ros_env):
    """An owner node with a RawSample publisher and a reader node, in a context of their own."""
    import rclpy
    from maglev_msgs.msg import RawSample
    from rclpy.executors import SingleThreadedExecutor

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    ns = f"/relay_test_{os.getpid()}_{time.monotonic_ns() % 10**6}"
    owner = rclpy.create_node("owner", namespace=ns, context=ctx)
    reader = rclpy.create_node("reader", namespace=ns, context=ctx)
    pub = owner.create_publisher(RawSample, "raw_sample", 10)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(reader)
    yield {"owner": owner, "reader": reader, "pub": pub, "executor": executor, "ns": ns}
    executor.shutdown()
    owner.destroy_node()
    reader.destroy_node()
    rclpy.try_shutdown(context=ctx)


def _spin_until(executor, done, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    return done()


def _sample(k):
    from maglev_msgs.msg import RawSample

    m = RawSample(seq=k, current=0.5 + k, coil_voltage=-1.0 * k)
    m.hall = [1.0, 2.0, 3.0, float(k)]
    m.header.frame_id = "magnet"
    return m


@pytest.mark.parametrize("poll_s", [0.001, 0.0])   # polling (shipped), woken by each write
def test_a_reader_gets_the_owners_messages_from_the_relays_node(ros, poll_s):
    from maglev_msgs.msg import RawSample
    from maglev_ros.relay import Relay

    got = []
    ros["reader"].create_subscription(RawSample, "raw_sample", got.append, 100)
    relay = Relay("owner_relay", ros["ns"], poll_s=poll_s)
    try:
        twin = relay.publisher(ros["pub"])
        assert _spin_until(ros["executor"], lambda: twin.get_subscription_count() == 1)
        assert all(twin.publish(_sample(k)) for k in range(50))
        assert _spin_until(ros["executor"], lambda: len(got) == 50), len(got)
        assert [m.seq for m in got] == list(range(50))          # in order, none lost
        assert got[7].current == 7.5 and got[7].coil_voltage == -7.0 and list(got[7].hall) == [1, 2, 3, 7]
        assert got[7].header.frame_id == "magnet"
        def writers():      # (a participant's node names come with discovery, a little later)
            return {i.node_name for i in ros["reader"].get_publishers_info_by_topic(f"{ros['ns']}/raw_sample")}

        assert _spin_until(ros["executor"], lambda: writers() == {"owner", "owner_relay"}), writers()
        assert relay.stats.sent == 50 and relay.stats.dropped == relay.stats.refused == 0
        assert relay.summary()["relay_sent"] == "50" and relay.summary()["relay_alive"] == "true"
    finally:
        assert relay.close() == 0              # end of file: it ends by itself, cleanly
    assert not relay.alive


def test_no_reader_no_copy_and_a_closed_relay_hands_the_message_back(ros):
    from maglev_ros.relay import Relay

    relay = Relay("owner_relay", ros["ns"])
    twin = relay.publisher(ros["pub"])
    time.sleep(0.3)
    assert twin.get_subscription_count() == 0
    assert twin.publish(_sample(1)) is True    # nothing to do: no reader
    assert relay.stats.skipped == 1 and relay.stats.sent == 0
    assert relay.close() == 0
    assert twin.publish(_sample(2)) is False   # the caller publishes it itself
    assert relay.stats.refused == 1


def test_a_reader_not_matched_to_the_twin_yet_gets_the_original_publish(ros):
    """The relay's node is discovered after the owner's: until the twin has as many readers
    as the original, a copy is handed back (the caller publishes it), not skipped."""
    from maglev_msgs.msg import RawSample
    from maglev_ros.relay import Relay

    relay = Relay("owner_relay", ros["ns"])
    os.kill(relay.process.pid, signal.SIGSTOP)   # its counts stay at 0: it matches no one
    try:
        twin = relay.publisher(ros["pub"])
        got = []
        ros["reader"].create_subscription(RawSample, "raw_sample", got.append, 10)
        assert _spin_until(ros["executor"], lambda: ros["pub"].get_subscription_count() == 1)
        time.sleep(0.06)                         # (the original's count is read every 50 ms)
        assert twin.get_subscription_count() == 0
        assert twin.publish(_sample(1)) is False  # handed back: publish it yourself
        assert relay.stats.unmatched == 1 and relay.stats.skipped == relay.stats.sent == 0
        assert relay.summary()["relay_unmatched"] == "1"
        os.kill(relay.process.pid, signal.SIGCONT)
        assert _spin_until(ros["executor"], lambda: twin.get_subscription_count() == 1)
        assert twin.publish(_sample(2)) is True
        assert _spin_until(ros["executor"], lambda: [m.seq for m in got] == [2]), [m.seq for m in got]
        assert relay.stats.sent == 1
    finally:
        os.kill(relay.process.pid, signal.SIGCONT)
        relay.close()


def test_a_dead_relay_hands_messages_back_and_a_full_pipe_drops_without_blocking(ros):
    from maglev_msgs.msg import RawSample
    from maglev_ros.relay import Relay

    ros["reader"].create_subscription(RawSample, "raw_sample", lambda _m: None, 10)
    relay = Relay("owner_relay", ros["ns"])
    try:
        twin = relay.publisher(ros["pub"])
        assert _spin_until(ros["executor"], lambda: twin.get_subscription_count() == 1)
        os.kill(relay.process.pid, signal.SIGSTOP)   # it reads nothing: the pipe fills
        n = 0                                  # (a write that waited for room would hang here)
        while relay.stats.dropped == 0 and n < 100_000:
            assert twin.publish(_sample(n))
            n += 1
        assert relay.stats.dropped == 1 and relay.stats.sent == n - 1 > 300, relay.stats
        os.kill(relay.process.pid, signal.SIGKILL)
        os.kill(relay.process.pid, signal.SIGCONT)
        relay.process.wait(5.0)
        assert twin.publish(_sample(0)) is False and relay.stats.refused == 1
        assert not relay.alive
    finally:
        relay.close()


def test_a_message_longer_than_one_atomic_pipe_write_is_handed_back(ros):
    from maglev_ros.relay import ATOMIC_WRITE, Relay
    from std_msgs.msg import String

    pub = ros["owner"].create_publisher(String, "long", 10)
    ros["reader"].create_subscription(String, "long", lambda _m: None, 10)
    relay = Relay("owner_relay", ros["ns"])
    try:
        twin = relay.publisher(pub)
        assert _spin_until(ros["executor"], lambda: twin.get_subscription_count() == 1)
        assert twin.publish(String(data="x" * (ATOMIC_WRITE // 2))) is True
        assert twin.publish(String(data="x" * ATOMIC_WRITE)) is False
        assert relay.stats.refused == 1 and relay.stats.sent == 1
    finally:
        relay.close()


def test_the_relay_ends_when_its_owner_is_killed(ros_env, tmp_path):
    """The relay never outlives its owner: SIGKILL of the owner closes the pipe, the relay
    reads end of file and exits (no orphan spinning on)."""
    script = tmp_path / "owner.py"
    script.write_text(textwrap.dedent("""
        import sys, time, rclpy
        from maglev_msgs.msg import RawSample
        from maglev_ros.relay import Relay
        rclpy.init()
        node = rclpy.create_node("killed_owner")
        relay = Relay("killed_owner_relay")
        relay.publisher(node.create_publisher(RawSample, "killed_owner_raw", 10))
        print(relay.process.pid, flush=True)
        time.sleep(60)
    """))
    owner = subprocess.Popen([sys.executable, str(script)], env=ros_env, stdout=subprocess.PIPE, text=True)
    try:
        relay_pid = int(owner.stdout.readline())
        owner.kill()
        owner.wait(5.0)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            try:
                os.kill(relay_pid, 0)
            except ProcessLookupError:
                break                          # gone (reaped by init: the owner is dead)
            with open(f"/proc/{relay_pid}/stat") as f:
                if f.read().split(")")[-1].split()[0] == "Z":
                    break                      # exited, a zombie until init reaps it
            time.sleep(0.05)
        else:
            os.kill(relay_pid, signal.SIGKILL)
            pytest.fail(f"relay {relay_pid} still running 10 s after its owner was killed")
    finally:
        if owner.poll() is None:
            owner.kill()


def test_bad_relay_arguments_name_the_value_and_the_rule(ros_env):
    from maglev_ros.relay import Relay, main
    from maglev_model.validation import ParameterError

    with pytest.raises(ParameterError, match=r"name = 'bad-name': expected a ROS node name"):
        Relay("bad-name")
    with pytest.raises(ParameterError, match=r"poll_s = -0.5: expected a finite value >= 0.0 and <= 1.0 \(s\)"):
        Relay("good_name", poll_s=-0.5)
    assert main(["--fd", "-1", "--counts-fd", "3", "--name", "x"]) == 2


def test_a_latched_topic_is_refused(ros):
    from maglev_ros.relay import Relay
    from maglev_model.validation import ParameterError
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from std_msgs.msg import String

    latched = ros["owner"].create_publisher(String, "latched", QoSProfile(
        depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    relay = Relay("owner_relay", ros["ns"])
    try:
        with pytest.raises(ParameterError, match=r"latched: durability = TRANSIENT_LOCAL: "
                                                 r"expected VOLATILE for a relayed topic"):
            relay.publisher(latched)
    finally:
        assert relay.close() == 0
