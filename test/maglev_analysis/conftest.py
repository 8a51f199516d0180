"""Fixtures of the maglev_analysis tests.

``demo_bag``
    ``(bag directory, the demo's JSON summary)`` of one ``./maglev demo --bag``
    run (lockstep, the real graph and recorder), made once per session for the
    tests that need a real bag (``test_report``, ``test_bagcolumns``).
"""

import json
import os
import subprocess
import sys

import pytest


@pytest.fixture(scope="session")
def demo_bag(tmp_path_factory, repo_root):
    prefixes = os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
    if str(repo_root / "install" / "maglev_msgs") not in prefixes:
        pytest.fail("the ROS environment is not set: run the tests with ./maglev test")
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(101 + (os.getpid() * 13 + 7) % 130)  # see test_recorder._graph_env
    tmp = tmp_path_factory.mktemp("demo_bag")
    bag = tmp / "demo_bag"
    demo = subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "demo", "--json", "--bag", str(bag),
                           "--log-dir", str(tmp / "logs")], env=env, capture_output=True, text=True,
                          timeout=900)
    if demo.returncode not in (0, 1) or not demo.stdout.strip():
        pytest.fail(f"demo did not run (rc {demo.returncode}): {demo.stderr[-2000:]}")
    return bag, json.loads(demo.stdout.strip().splitlines()[-1])
