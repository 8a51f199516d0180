"""The entry scripts' process machinery (maglev_bringup.graph, sim_rig), with stub nodes.

A temporary workspace (``MAGLEV_ROOT``) holds stub executables at
``install/<pkg>/lib/<pkg>/<exe>`` that behave like the hardest real nodes:
one ignores SIGINT (needs SIGTERM), one ignores SIGINT and SIGTERM (needs
SIGKILL) and starts a grandchild in its process group. These tests need
no ROS graph, so they run before the nodes exist; the real graph is in
``test_graph_lockstep.py``.
"""

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from maglev_bringup import graph as G

STUB = textwrap.dedent("""\
    #!{python}
    import os, signal, subprocess, sys, time
    behaviour = {behaviour!r}
    pidfile = os.environ["STUB_PIDS"]
    with open(pidfile, "a") as f:
        f.write(f"{{os.getpid()}} {{os.path.basename(sys.argv[0])}}\\n")
    if behaviour in ("stubborn", "hard"):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    if behaviour == "hard":
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        child = subprocess.Popen([sys.executable, "-c",
            "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); "
            "signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(600)"])
        with open(pidfile, "a") as f:
            f.write(f"{{child.pid}} grandchild\\n")
    print("stub", behaviour, "argv", sys.argv[1:], flush=True)
    if behaviour == "crash":
        time.sleep(0.5)
        sys.exit(3)
    while True:
        time.sleep(0.1)
""")


def _workspace(tmp_path: Path, behaviours: dict) -> Path:
    root = tmp_path / "ws"
    (root / "config").mkdir(parents=True)
    for node in ("sim", "estimator", "controller", "recorder", "driver"):
        (root / "config" / f"{node}.yaml").write_text("/**:\n  ros__parameters: {}\n")
    table = {"sim": ("maglev_sim", "sim"), "estimator": ("maglev_estimator", "estimator"),
             "controller": ("maglev_control", "controller"), "recorder": ("maglev_analysis", "recorder"),
             "driver": ("maglev_driver", "driver"), "board_emulator": ("maglev_sim", "board_emulator")}
    for name, (pkg, exe) in table.items():
        d = root / "install" / pkg / "lib" / pkg
        d.mkdir(parents=True, exist_ok=True)
        path = d / exe
        path.write_text(STUB.format(python=sys.executable, behaviour=behaviours.get(name, "polite")))
        path.chmod(0o755)
    return root


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rpartition(")")[2].split()[0]
    except OSError:
        return False
    return state != "Z"


def _pids(pidfile: Path) -> list[tuple[int, str]]:
    if not pidfile.exists():
        return []
    return [(int(a), b) for a, b in (line.split() for line in pidfile.read_text().splitlines())]


def _wait_pids(pidfile: Path, n: int, timeout: float = 10.0) -> list[tuple[int, str]]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = _pids(pidfile)
        if len(got) >= n:
            return got
        time.sleep(0.05)
    return _pids(pidfile)


@pytest.fixture
def stub_env(tmp_path):
    def make(behaviours):
        root = _workspace(tmp_path, behaviours)
        env = dict(os.environ)
        env["MAGLEV_ROOT"] = str(root)
        env["AMENT_PREFIX_PATH"] = ""
        env["STUB_PIDS"] = str(tmp_path / "pids.txt")
        return root, env, tmp_path / "pids.txt"
    return make


def test_commands_have_params_file_namespace_and_sim_time(tmp_path, stub_env):
    root, env, _ = stub_env({})
    specs = G.sim_graph("lockstep", "sim", record=True, bag_dir=str(tmp_path / "bag"), root=root)
    assert [s.name for s in specs] == ["sim", "estimator", "controller", "recorder"]
    graph = G.Graph(specs, namespace="rig2", root=root)
    cmds = {s.name: c for s, c in zip(specs, graph.commands())}
    for name, cmd in cmds.items():
        assert cmd[0] == str(root / "install" / specs[[s.name for s in specs].index(name)].package
                             / "lib" / specs[[s.name for s in specs].index(name)].package
                             / specs[[s.name for s in specs].index(name)].executable)
        text = " ".join(cmd)
        assert f"--params-file {root}/config/{name}.yaml" in text
        assert "-r __ns:=/rig2" in text
        assert "-r /clock:=/rig2/clock" in text
        assert ("use_sim_time:=true" in text) == (name != "sim")
    assert "mode:=lockstep" in " ".join(cmds["sim"])
    assert f"bag_name:=bag" in " ".join(cmds["recorder"])
    rt = G.Graph(G.sim_graph("realtime", "sim", root=root), root=root).commands()
    assert not any("use_sim_time" in " ".join(c) for c in rt)
    assert not any("__ns" in " ".join(c) for c in rt)
    emu = G.sim_graph("lockstep", "emulator", root=root)
    assert [s.name for s in emu] == ["board_emulator", "driver", "estimator", "controller"]
    assert "--lockstep" in emu[0].args
    real = G.rig_graph("10.0.0.5", 47002, root=root)
    assert [s.name for s in real] == ["driver", "estimator", "controller"]
    assert "board_address:=10.0.0.5" in " ".join(real[0].command(root))


def test_composition_keeps_every_node_its_parameters(tmp_path, stub_env):
    root, _, _ = stub_env({})
    specs = G.sim_graph("lockstep", "sim", record=True, root=root, compose="all", executor="events",
                        rt_priority=50)
    assert [s.name for s in specs] == ["rig", "recorder"]
    rig = G.Graph(specs, namespace="r3", root=root).commands()[0]
    text = " ".join(rig)
    assert rig[0].endswith("maglev_bringup/lib/maglev_bringup/composed")
    assert rig[1:4] == ["sim", "estimator", "controller"] and "--direct" in rig
    with pytest.raises(ValueError, match=r"compose = 'composed': expected one of"):
        G.sim_graph("realtime", "sim", root=root, compose="composed")
    for name in ("sim", "estimator", "controller"):
        assert f"--params {name}={root}/config/{name}.yaml" in text
    # the sim keeps the system clock (it publishes /clock); the others follow it
    assert "--param sim:mode:=lockstep" in text and "sim:use_sim_time" not in text
    assert "--param estimator:use_sim_time:=true" in text and "--param controller:use_sim_time:=true" in text
    assert "--param estimator:hall_steady:=model" in text
    # node-wide arguments once, after --ros-args; no __node rename of the hosted nodes
    tail = rig[rig.index("--ros-args"):]
    assert "-r" in tail and "__ns:=/r3" in tail and not any("__node" in a for a in rig)
    env = {s.name: s.env for s in specs}
    assert env["rig"]["MAGLEV_EXECUTOR"] == "events" and env["rig"]["MAGLEV_RT_PRIORITY"] == "50"
    assert "MAGLEV_RT_PRIORITY" not in env["recorder"]  # the recorder is not on the control path
    # at SCHED_FIFO no BLAS worker threads (they spin waiting for work and never yield)
    assert env["rig"]["OPENBLAS_NUM_THREADS"] == "1" and "OPENBLAS_NUM_THREADS" not in env["recorder"]
    board = {s.name: s.env for s in G.sim_graph("realtime", "emulator", root=root, rt_priority=50)}
    assert board["board_emulator"]["MAGLEV_RT_PRIORITY"] == "50"    # it stands for the board
    assert board["board_emulator"]["OMP_NUM_THREADS"] == "1"
    direct = G.sim_graph("realtime", "sim", root=root, compose="direct")
    assert [s.name for s in direct] == ["sim", "estimator_controller"]
    assert "--param estimator:use_sim_time" not in " ".join(direct[1].args)
    with pytest.raises(ValueError, match=r"compose = 'fast': expected one of"):
        G.sim_graph("lockstep", "sim", root=root, compose="fast")
    with pytest.raises(ValueError, match=r"rt_priority = 120: expected an integer 0..99"):
        G.sim_graph("realtime", "sim", root=root, rt_priority=120)
    # with the board emulator, "all" hosts its driver (the emulator stays its own process)
    board = G.sim_graph("lockstep", "emulator", root=root, compose="all")
    assert [s.name for s in board] == ["board_emulator", "rig"]
    assert board[1].args[:3] == ["driver", "estimator", "controller"]
    with pytest.raises(ValueError, match=r"compose = 'all': needs the nodes"):
        G.compose_specs([s for s in G.sim_graph("lockstep", "sim", root=root) if s.name != "sim"],
                        "all")


def test_bad_namespace_and_mode_are_refused():
    with pytest.raises(ValueError, match="namespace"):
        G.validate_namespace("9rig")
    with pytest.raises(ValueError, match="mode"):
        G.sim_graph("fast")
    assert G.validate_namespace("/rig1/") == "rig1"


def test_stop_escalates_and_reaps_everything(stub_env, tmp_path):
    root, env, pidfile = stub_env({"estimator": "stubborn", "controller": "hard"})
    graph = G.Graph(G.sim_graph("lockstep", "sim", root=root), env=env, root=root,
                    log_dir=tmp_path / "logs", sigint_timeout=1.0, sigterm_timeout=1.0,
                    clean_shm=False)
    # started from a background job (``cmd &`` without job control, nohup), the entry script
    # ignores SIGINT; its children must not inherit that, or SIGINT never stops them
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        graph.start()
    finally:
        signal.signal(signal.SIGINT, old)
    pids = _wait_pids(pidfile, 4)
    assert len(pids) == 4, pids
    assert all(_alive(p) for p, _ in pids)
    t0 = time.monotonic()
    codes = graph.stop()
    assert time.monotonic() - t0 < 8.0
    assert not [p for p, _ in pids if _alive(p)]
    assert codes["sim"] in (-signal.SIGINT, 1)
    assert codes["estimator"] == -signal.SIGTERM
    assert codes["controller"] == -signal.SIGKILL
    assert graph.stop() == codes  # idempotent
    assert "stub polite" in (tmp_path / "logs" / "sim.log").read_text()


def _start_sim_rig(env, tmp_path, *extra):
    log = open(tmp_path / "sim_rig.out", "wb")
    # one process per (stub) node: the reaping of every child is what these tests are about
    proc = subprocess.Popen([sys.executable, "-m", "maglev_bringup.sim_rig", "--log-dir",
                             str(tmp_path / "logs"), "--compose", "separate", *extra], env=env, stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)
    return proc, tmp_path / "sim_rig.out"


def _wait_text(path: Path, text: str, timeout: float = 15.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text(errors="replace"):
            return True
        time.sleep(0.05)
    return False


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_to_sim_rig_leaves_no_child(stub_env, tmp_path, sig):
    root, env, pidfile = stub_env({"estimator": "stubborn", "controller": "hard"})
    proc, out = _start_sim_rig(env, tmp_path, "--record")
    try:
        assert _wait_text(out, "sim_rig: running"), out.read_text()
        pids = _wait_pids(pidfile, 5)
        assert len(pids) == 5, pids
        os.kill(proc.pid, sig)
        assert proc.wait(timeout=20) == 0, out.read_text()
        survivors = [(p, n) for p, n in pids if _alive(p)]
        assert not survivors, (survivors, out.read_text())
        assert "stopping (signal" in out.read_text()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        for p, _ in _pids(pidfile):
            if _alive(p):
                os.kill(p, signal.SIGKILL)


def test_sim_rig_killed_hard_children_follow(stub_env, tmp_path):
    """SIGKILL to the entry script: PR_SET_PDEATHSIG ends the (polite) nodes."""
    root, env, pidfile = stub_env({})
    proc, out = _start_sim_rig(env, tmp_path)
    try:
        assert _wait_text(out, "sim_rig: running"), out.read_text()
        pids = _wait_pids(pidfile, 3)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=5)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and any(_alive(p) for p, _ in pids):
            time.sleep(0.05)
        assert not [p for p, _ in pids if _alive(p)]
    finally:
        for p, _ in _pids(pidfile):
            if _alive(p):
                os.kill(p, signal.SIGKILL)


def test_dying_node_stops_the_graph(stub_env, tmp_path):
    root, env, pidfile = stub_env({"controller": "crash"})
    proc, out = _start_sim_rig(env, tmp_path)
    try:
        assert proc.wait(timeout=20) == 1, out.read_text()
        text = out.read_text()
        assert "controller exited with status 3" in text
        assert not [p for p, _ in _pids(pidfile) if _alive(p)]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_missing_executable_is_an_error(stub_env, tmp_path):
    root, env, pidfile = stub_env({})
    (root / "install" / "maglev_control" / "lib" / "maglev_control" / "controller").unlink()
    proc, out = _start_sim_rig(env, tmp_path)
    assert proc.wait(timeout=20) == 1
    assert "maglev_control/controller not found" in out.read_text()
    assert not [p for p, _ in _pids(pidfile) if _alive(p)]


def test_bad_arguments_exit_2(stub_env, tmp_path):
    root, env, _ = stub_env({})
    r = subprocess.run([sys.executable, "-m", "maglev_bringup.sim_rig", "--ns", "1bad"], env=env,
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "namespace" in r.stderr


def test_stale_shm_cleaning_only_removes_unlocked_unused_sets(tmp_path):
    import fcntl
    shm = tmp_path / "shm"
    shm.mkdir()
    old = time.time() - 3600
    names = {
        "stale": ["fastrtps_0123456789abcdef", "fastrtps_0123456789abcdef_el"],
        "locked": ["fastrtps_aaaaaaaaaaaaaaaa", "fastrtps_aaaaaaaaaaaaaaaa_el"],
        "young": ["fastrtps_bbbbbbbbbbbbbbbb", "fastrtps_bbbbbbbbbbbbbbbb_el"],
        "nolock": ["fastrtps_cccccccccccccccc"],
        "port": ["fastrtps_port7411", "fastrtps_port7411_el", "sem.fastrtps_port7411_mutex"],
        "mapped": ["fastrtps_dddddddddddddddd", "fastrtps_dddddddddddddddd_el"],
    }
    for group, files in names.items():
        for f in files:
            (shm / f).write_bytes(b"\0" * 64)
            if group != "young":
                os.utime(shm / f, (old, old))
    held = open(shm / "fastrtps_aaaaaaaaaaaaaaaa_el", "ab")
    fcntl.flock(held, fcntl.LOCK_EX)
    mapped = open(shm / "fastrtps_dddddddddddddddd", "rb")  # open by this process
    try:
        # the "used" check reads /dev/shm paths only; make this tmp dir count as one
        real = G._open_shm_paths
        G._open_shm_paths = lambda *a: {str(shm / "fastrtps_dddddddddddddddd")}
        try:
            removed = {Path(p).name for p in G.clean_stale_shm(shm)}
        finally:
            G._open_shm_paths = real
    finally:
        held.close()
        mapped.close()
    assert removed == set(names["stale"]) | set(names["port"])
    left = {p.name for p in shm.iterdir()}
    for group in ("locked", "young", "nolock", "mapped"):
        assert set(names[group]) <= left


def test_shm_dry_run_never_touches_files_of_live_participants():
    """On the real /dev/shm: whatever would be removed is neither mapped/open by a
    visible process nor lock-held (the two proofs agree), and a dry run removes nothing."""
    import fcntl
    would = G.clean_stale_shm(dry_run=True)
    used = G._open_shm_paths() or set()
    assert not [p for p in would if p in used]
    for p in would:
        if p.endswith("_el") and os.path.exists(p):
            fd = os.open(p, os.O_RDWR)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # free: nobody holds it
                fcntl.flock(fd, fcntl.LOCK_UN)
            finally:
                os.close(fd)


def test_rig_entry_script_real_board(stub_env, tmp_path):
    """``rig``: driver (board address from config or the command line) + estimator +
    controller, no sim; SIGTERM stops all of them."""
    root, env, pidfile = stub_env({"driver": "stubborn"})
    composed = G.rig_graph("10.1.2.3", 47100, root=root, compose="direct", executor="events")
    assert [s.name for s in composed] == ["driver", "estimator_controller"]
    assert composed[1].args[:2] == ["estimator", "controller"] and "--direct" in composed[1].args
    # the shipped default hosts the driver, the estimator and the controller in one process
    hosted = G.rig_graph("10.1.2.3", 47100, root=root, compose="all", executor="events")
    assert [s.name for s in hosted] == ["rig"]
    assert hosted[0].args[:3] == ["driver", "estimator", "controller"] and "--direct" in hosted[0].args
    assert "driver:board_address:=10.1.2.3" in hosted[0].args
    r = subprocess.run([sys.executable, "-m", "maglev_bringup.rig", "--dry-run", "--compose", "separate",
                        "--board-address", "10.1.2.3", "--board-port", "47100"], env=env,
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert [Path(line.split()[0]).name for line in lines] == ["driver", "estimator", "controller"]
    assert "board_address:=10.1.2.3" in lines[0] and "board_port:=47100" in lines[0]
    assert not any("use_sim_time" in line for line in lines)
    log = open(tmp_path / "rig.out", "wb")
    proc = subprocess.Popen([sys.executable, "-m", "maglev_bringup.rig", "--log-dir", str(tmp_path / "rl"),
                             "--compose", "separate"],
                            env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        assert _wait_text(tmp_path / "rig.out", "rig: running")
        pids = _wait_pids(pidfile, 3)
        assert len(pids) == 3
        os.kill(proc.pid, signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
        assert not [p for p, _ in pids if _alive(p)]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_sim_deadline_counters_and_on_time_fraction():
    d = {"seq": "2000", "missing_commands": "20", "late_commands": "5", "overruns": "3"}
    c = G.sim_counters(d)
    assert c == {"seq": 2000, "missing_commands": 20, "late_commands": 5, "overruns": 3}
    assert G.on_time_fraction(None, c) == pytest.approx(0.99)  # no histogram: 1 - missing/ticks
    assert G.sim_counters({**d, "seq": "n/a"}) is None and G.sim_counters({"seq": "1"}) is None
    # real time: answered before the next tick, between two readings
    a = G.sim_counters({**d, "latency_samples": "1990", "late_answers": "10"})
    b = G.sim_counters({**d, "seq": "3000", "latency_samples": "2985", "late_answers": "25"})
    assert G.on_time_fraction(a, b) == pytest.approx((995 - 15) / 1000)
    # deadlines the sim skipped after an overrun (no catch-up) count as ticks not on time
    a2 = G.sim_counters({**d, "latency_samples": "1990", "late_answers": "10", "skipped_ticks": "4"})
    b2 = G.sim_counters({**d, "seq": "3000", "latency_samples": "2985", "late_answers": "25",
                         "skipped_ticks": "14"})
    assert G.on_time_fraction(a2, b2) == pytest.approx((995 - 15) / 1010)
    assert math.isnan(G.on_time_fraction(b, b))


def test_sim_rig_and_rig_host_the_rig_in_one_process_by_default(ros_env):
    """The shipped default: the rig's hardware node (sim, or the driver of the board
    emulator or of the real rig), the estimator and the controller in one ``composed``
    process, the control loop by calls (``--direct``)."""
    for prog, argv, hardware in (("sim_rig", ["--mode", "realtime"], "sim"),
                                 ("sim_rig", ["--board", "emulator"], "driver"),
                                 ("rig", [], "driver")):
        r = subprocess.run([sys.executable, "-m", f"maglev_bringup.{prog}", "--dry-run", *argv],
                           env=ros_env, capture_output=True, text=True, timeout=30)
        assert r.returncode == 0, r.stderr
        rig = next(line for line in r.stdout.splitlines() if "/composed " in line).split()
        assert Path(rig[0]).name == "composed" and "--direct" in rig, (prog, rig)
        assert rig[1:4] == [hardware, "estimator", "controller"], (prog, rig)
        assert "maglev_driver/driver " not in r.stdout and "estimator/estimator " not in r.stdout
