"""The benchmarks' helpers (maglev_bench.common): the process helper ``Proc``, and the Fast
DDS transports of the matrix's ``shm_only`` and ``udp_only`` variants."""
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from maglev_bench import common
from maglev_bench.common import Proc

NS = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"


def test_the_last_line_of_a_child_that_has_exited_is_found():
    """A child's last line, written just before it exits, is found after the exit (the
    reader thread may still be reading it when the child is reaped); a line never written
    is not."""
    for _ in range(20):
        proc = Proc([sys.executable, "-c", "print('{\"ticks\": 1}', flush=True)"])
        assert proc.wait(30.0) == 0
        assert proc.wait_for_line('"ticks"', 5.0)
        assert not proc.wait_for_line("never written", 0.5)
        proc.stop()


def test_a_transport_profile_comes_with_the_range_rmw_leaves_alone():
    base = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "FASTDDS_DEFAULT_PROFILES_FILE": "/x.xml"}
    default = common.dds_env(base)
    assert default["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert not set(common.PROFILE_ENVS) & set(default)          # rmw's own transports
    for transport in ("shm", "udp"):
        env = common.dds_env(base, transport=transport)
        assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
        (path,) = {env[key] for key in common.PROFILE_ENVS}
        root = ET.fromstring(Path(path).read_text())
        types = [d.findtext(f"{NS}type") for d in root.iter(f"{NS}transport_descriptor")]
        assert types == [transport.upper() if transport == "shm" else "UDPv4"]
        assert root.find(f"{NS}participant/{NS}rtps/{NS}useBuiltinTransports").text == "false"
    with pytest.raises(ValueError, match="transport = 'tcp': expected one of"):
        common.dds_env(base, transport="tcp")


def test_the_udp_profile_discovers_on_this_host_only():
    root = ET.fromstring(common._PROFILE_HEAD + common.TRANSPORT_PROFILES["udp"] + "</profiles>")
    builtin = root.find(f"{NS}participant/{NS}rtps/{NS}builtin")
    peers = builtin.findall(f"{NS}initialPeersList/{NS}locator/{NS}udpv4/{NS}address")
    assert [a.text for a in peers] == ["127.0.0.1"]
    assert builtin.find(f"{NS}metatrafficMulticastLocatorList") is None
    assert len(builtin.findall(f"{NS}metatrafficUnicastLocatorList/{NS}locator")) == 1
    assert root.find(f"{NS}transport_descriptors/{NS}transport_descriptor/"
                     f"{NS}maxInitialPeersRange").text == "32"


PEER = r"""
import os, sys, time
import rclpy
from std_msgs.msg import String
me, other = sys.argv[1], sys.argv[2]
rclpy.init(); n = rclpy.create_node("peer_" + me)
pub = n.create_publisher(String, "/from_" + me, 10)
got = []
n.create_subscription(String, "/from_" + other, got.append, 10)
end = time.monotonic() + 30
while time.monotonic() < end and len(got) < 20:
    pub.publish(String(data=me)); rclpy.spin_once(n, timeout_sec=0.02)
for _ in range(50):     # the other one may still be counting
    pub.publish(String(data=me)); rclpy.spin_once(n, timeout_sec=0.02)
shm = {l.split()[-1] for l in open("/proc/self/maps") if "/dev/shm/fastrtps" in l}
sockets = set()
for fd in os.listdir("/proc/self/fd"):
    try:
        target = os.readlink(f"/proc/self/fd/{fd}")
    except OSError:     # the directory's own descriptor, closed meanwhile
        continue
    if target.startswith("socket:"):
        sockets.add(target)
udp = {line.split()[9] for line in open("/proc/net/udp").read().splitlines()[1:]}
n_udp = sum(1 for s in sockets if s[8:-1] in udp)
print(f"GOT {len(got)} SHM {len(shm)} UDP {n_udp}", flush=True)
"""


@pytest.mark.graph
@pytest.mark.parametrize("transport,domain", [("default", 74), ("shm", 75), ("udp", 76)])
def test_each_transport_variant_is_the_transport_it_names(ros_env, tmp_path, transport, domain):
    """Two processes of one variant talk to each other, on the transports it names only:
    the default (rmw's LOCALHOST) maps Fast DDS's shared memory and opens UDP sockets,
    ``shm`` opens no UDP socket, ``udp`` maps no shared memory."""
    script = tmp_path / "peer.py"
    script.write_text(PEER)
    env = common.dds_env({**ros_env, "ROS_DOMAIN_ID": str(domain)}, transport=transport)
    peers = [subprocess.Popen([sys.executable, str(script), me, other], env=env, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
             for me, other in (("a", "b"), ("b", "a"))]
    outs = []
    for p in peers:
        try:
            outs.append(p.communicate(timeout=60)[0])
        finally:
            p.kill()
    for out in outs:
        line = next((l for l in out.splitlines() if l.startswith("GOT")), None)
        assert line is not None, out
        got, shm, udp = (int(v) for v in line.split()[1::2])
        assert got >= 20, out
        assert (shm > 0, udp > 0) == {"default": (True, True), "shm": (True, False),
                                      "udp": (False, True)}[transport], out
