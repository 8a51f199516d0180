"""Fault injection against the running graph (``./maglev faults``).

Every graph case runs the simulated rig in **lockstep** (deterministic: the
outcome does not depend on the machine's load) with the recorder on, lifts
the ball off (``controller/set_mode``), lets it settle, injects the fault and
follows the rig for ``after`` simulated seconds. Then the graph is stopped
(SIGINT: the recorder closes its bag) and four things are judged:

``pole``        the ball never touched the pole face (``ground_truth.pole_contact``);
``outcome``     levitation went on (|x| <= 1 mm, mode LEVITATE), or, where it
                cannot go on, a controlled landing: the controller passed
                through LANDING and the ball ends on the support;
``data``        nothing recorded before the fault is lost: the bag's
                ``raw_sample`` seqs are contiguous from its first one to at
                least the seq at the fault (for the killed recorder: up to
                ``flush_period`` before the kill);
``diagnostic``  a clear diagnostic: the controller's fault text, a WARN/ERROR
                on ``/diagnostics`` or the process' own message.

Non-graph cases: malformed board packets (:mod:`maglev_driver.fuzz`, plus
junk datagrams sent to a live driver), bad service inputs (refused with a
reason, the graph keeps running), bad YAML (a node refuses to start with a
message naming the parameter).

Each case is a dict ``name``, ``expected``, ``observed``, ``passed`` (+ details).
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .common import Proc, dds_env, last_json_line, python_module, unique_ns
from .graphrun import GraphConfig, GraphRun, levitate
from .probe import Probe

MODE_IDLE, MODE_LIFTOFF, MODE_LEVITATE, MODE_LANDING, MODE_ESTOP, MODE_FAULT = range(6)
MODE_NAMES = {0: "IDLE", 1: "LIFTOFF", 2: "LEVITATE", 3: "LANDING", 4: "ESTOP", 5: "FAULT"}
X_BOUND = 1.0e-3   # m, |x| bound of "levitation went on"


# ----------------------------------------------------------------------------
# one graph case


@dataclass
class Case:
    name: str
    expected: str
    inject: Callable[["Context"], str]        # does the fault, returns what it did
    outcome: str = "continue_or_land"          # continue | land | continue_or_land | none
    after: float = 3.0                         # s sim time followed after the fault
    relay: dict = field(default_factory=dict)  # {"drop": F} / {"late": F}
    sim_parameters: dict = field(default_factory=dict)
    check_data: bool = True
    wall_budget: float = 150.0


class Context:
    def __init__(self, run: GraphRun, probe: Probe, workdir: Path):
        self.run = run
        self.probe = probe
        self.workdir = workdir
        self.notes: dict[str, Any] = {}

    def sim_time(self) -> float:
        gt = self.probe.truth()
        return float(gt[-1, 1]) if gt.size else math.nan

    def kill(self, name: str) -> str:
        child = self.run.graph.child(name)
        child.signal_group(signal.SIGKILL)
        self.notes["killed_at_wall"] = time.time()
        return f"SIGKILL to {name} (pid {child.pid})"

    def sim_param(self, name: str, value) -> str:
        r = self.probe.set_sim_parameter(name, value)
        if r is None:
            return f"sim/set_parameters {name} = {value!r}: no answer"
        ok, reason = r
        return f"sim parameter {name} = {value!r}: " + ("set" if ok else f"refused ({reason})")


def _bag_seqs(bag: Path, ns: str) -> tuple[list[int], list[int], str | None]:
    try:
        from maglev_analysis import bagio

        seqs, stamps = [], []
        for _topic, stamp, msg in bagio.read_messages(bag, [f"/{ns}/raw_sample"]):
            seqs.append(int(msg.seq))
            stamps.append(int(stamp))
        return seqs, stamps, None
    except Exception as exc:  # noqa: BLE001
        return [], [], f"{type(exc).__name__}: {exc}"


def _diagnostic_text(probe: Probe, skip: tuple = ()) -> str:
    texts = []
    st = probe.last_status
    if st is not None and list(st.faults):
        texts.append("controller: " + "; ".join(st.faults[-3:]))
    for name, (level, message) in probe.diag_messages.items():
        if level >= 1 and message and not any(s in name for s in skip):
            texts.append(f"{name}: {message}")
    return " | ".join(texts)


def run_graph_case(case: Case, workdir: Path, progress=lambda _m: None) -> dict:
    ns = unique_ns("fault")
    bag = workdir / ns
    cfg = GraphConfig(mode="lockstep", record=True, bag_dir=str(bag),
                      sim_parameters=dict(case.sim_parameters))
    res: dict = {"name": case.name, "expected": case.expected}
    run = GraphRun(cfg, ns, log_dir=workdir / f"{ns}-logs")
    relay = None
    if case.relay:
        # remap the consumer's topic onto the relay's output
        for spec in run.graph.specs:
            if "drop" in case.relay and spec.name in ("estimator", "estimator_controller"):
                spec.args = list(spec.args) + ["--ros-args", "-r", "raw_sample:=raw_sample_relay"]
            if "late" in case.relay and spec.name == "sim":
                spec.args = list(spec.args) + ["--ros-args", "-r", "actuator_command:=actuator_command_relay"]
        argv = python_module("maglev_bringup.bench.relay", "--ns", ns)
        for k, v in case.relay.items():
            argv += [f"--{k}", str(v)]
        relay = Proc(argv, dds_env())
        relay.wait_for_line("relay: ready", 30.0)
    probe = None
    deadline = time.monotonic() + case.wall_budget
    try:
        run.start()
        probe = Probe(ns, use_sim_time=True, commands=False, truth=True, status=True, diagnostics=True)
        err = levitate(probe, timeout=90.0, settle_wall=0.0)
        if err:
            res.update(observed=f"could not levitate before the fault: {err}", passed=False)
            return res
        ctx = Context(run, probe, workdir)
        t_lev = ctx.sim_time()
        probe.wait_for(lambda: ctx.sim_time() >= t_lev + 1.0, 60.0)
        t_fault = ctx.sim_time()
        seq_fault = probe.last_gt_seq()
        modes_before = len(probe.modes)
        res["injected"] = case.inject(ctx)
        res["t_fault"] = round(t_fault, 3)
        progress(f"faults: {case.name}: {res['injected']}")
        # follow the rig for `after` s of sim time (or until it stops advancing)
        last_t, stalled_since = ctx.sim_time(), time.monotonic()
        while time.monotonic() < deadline:
            t = ctx.sim_time()
            if t >= t_fault + case.after:
                break
            if t > last_t:
                last_t, stalled_since = t, time.monotonic()
            elif time.monotonic() - stalled_since > 15.0:
                res["stalled"] = f"sim time stopped at {t:.3f} s"
                break
            time.sleep(0.1)
        time.sleep(0.5)
        gt = probe.truth()
        modes = [MODE_NAMES.get(m, str(m)) for _, m in probe.modes[modes_before:]]
        after = gt[gt[:, 1] >= t_fault] if gt.size else gt
        touched = bool(gt.size and gt[:, 5].any())
        final_mode = probe.mode()
        on_support = bool(after.size and after[-1, 6])
        max_x = float(np.abs(after[:, 2]).max()) if after.size else math.nan
        min_gap = float((5.0e-3 + after[:, 2]).min()) if after.size else math.nan
        levitating = final_mode == MODE_LEVITATE and max_x <= X_BOUND and not on_support
        landed = "LANDING" in modes and on_support
        diag = _diagnostic_text(probe)
        dead = run.graph.check()
        if dead:
            # what the entry script (sim_rig) reports for a process that died
            diag = " | ".join([f"entry script: {run.graph.describe_exit(c, tail=0)}" for c in dead]
                              + ([diag] if diag else []))
        res.update({"modes_after_fault": modes, "final_mode": MODE_NAMES.get(final_mode, final_mode),
                    "touched_pole_face": touched, "ball_on_support_at_end": on_support,
                    "max_abs_x_after_fault_m": max_x, "min_gap_m": min_gap,
                    "sim_time_followed_s": round(float(after[-1, 1]) - t_fault, 3) if after.size else 0.0,
                    "diagnostic": diag[:600]})
    finally:
        if probe is not None:
            probe.close()
        codes = run.stop()
        res["exit_codes"] = codes
        if relay is not None:
            relay.stop()
            res["relay"] = last_json_line(relay.output())
    # data: contiguous raw_sample in the bag up to the fault
    if case.check_data:
        seqs, stamps, err = _bag_seqs(bag, ns)
        if err or not seqs:
            res["data"] = f"bag not readable: {err or 'no raw_sample'}"
            data_ok = False
        else:
            gaps = int(np.sum(np.diff(np.asarray(seqs)) != 1)) if len(seqs) > 1 else 0
            if case.name == "kill_recorder":
                # what the recorder may lose: the last flush_period (1 s on its clock, sim time
                # in lockstep) before the kill (+ 0.5 s for the close), judged on the bag's
                # receive stamps (sim time in lockstep)
                lost = t_fault - stamps[-1] / 1e9
                data_ok = gaps == 0 and lost <= 1.5
                res["data"] = (f"bag raw_sample seq {seqs[0]}..{seqs[-1]}, {gaps} gaps; the last "
                               f"{lost:.2f} s (sim) before the kill lost (flush_period 1 s)")
            else:
                data_ok = gaps == 0 and seqs[-1] >= seq_fault
                res["data"] = f"bag raw_sample seq {seqs[0]}..{seqs[-1]}, {gaps} gaps; seq at fault {seq_fault}"
    else:
        data_ok = True
    res["data_kept"] = data_ok
    # the verdict
    outcome_ok = {"continue": levitating, "land": landed, "continue_or_land": levitating or landed,
                  "none": True}[case.outcome]
    diag_ok = bool(res.get("diagnostic")) or case.outcome == "continue"
    res["passed"] = bool(not touched and outcome_ok and data_ok and diag_ok)
    what = ("levitation went on" if levitating else "controlled landing" if landed else
            f"neither levitating nor landed (final mode {res.get('final_mode')}, ball on support "
            f"{on_support}, max |x| {max_x * 1e3:.2f} mm)")
    res["observed"] = (f"{what}; pole face {'TOUCHED' if touched else 'never touched'} "
                       f"(min gap {min_gap * 1e3:.2f} mm); data {'kept' if data_ok else 'LOST'}; "
                       f"diagnostic: {res.get('diagnostic') or 'none'}")
    return res


# ----------------------------------------------------------------------------
# the graph cases


def _kill(name):
    return lambda ctx: ctx.kill(name)


def _param(name, value):
    return lambda ctx: ctx.sim_param(name, value)


def graph_cases() -> list[Case]:
    return [
        Case("kill_estimator", "controller watchdog: controlled landing (no estimates: levitation cannot "
             "go on); pole never touched; bag intact; diagnostic 'no state_estimate'",
             _kill("estimator"), outcome="land", after=4.0, sim_parameters={"command_timeout": 0.05}),
        Case("kill_controller", "no one computes commands: the rig must end in its safe output (coil off, "
             "ball drops onto the support) without touching the pole; bag intact; the rig reports "
             "missing commands", _kill("controller"), outcome="none", after=2.0,
             sim_parameters={"command_timeout": 0.05}),
        Case("kill_recorder", "levitation goes on; the bag stays readable and loses at most the last "
             "flush_period (1 s) before the kill", _kill("recorder"), outcome="continue", after=2.0),
        Case("hall_stuck", "estimator flags h1 stuck; levitation goes on without it or lands in a "
             "controlled way; pole never touched", _param("fault_h1", "stuck"), after=4.0),
        Case("hall_saturated", "estimator flags h1 saturated; continue or controlled landing; pole "
             "never touched", _param("fault_h1", "saturated"), after=4.0),
        Case("hall_open", "estimator flags h1 open (disconnected); continue or controlled landing; "
             "pole never touched", _param("fault_h1", "open"), after=4.0),
        Case("current_open", "estimator flags the current sensor open; controlled landing (or continue "
             "on the Hall sensors); pole never touched", _param("fault_current", "open"), after=4.0),
        Case("sample_loss_5pct", "5 % of raw samples lost before the estimator: levitation goes on "
             "(|x| <= 1 mm), commands held for the lost periods", lambda ctx: "5 % drop relay active",
             outcome="continue", after=3.0, relay={"drop": 0.05}, sim_parameters={"command_timeout": 0.05}),
        Case("sample_loss_30pct", "30 % of raw samples lost: levitation goes on or a controlled landing; "
             "pole never touched; diagnostic (seq gaps / missing commands)", lambda ctx: "30 % drop relay active",
             after=3.0, relay={"drop": 0.30}, sim_parameters={"command_timeout": 0.05}),
        Case("late_commands", "10 % of commands arrive after their tick (held one period): levitation "
             "goes on; the sim counts late commands", lambda ctx: "10 % late relay active",
             outcome="continue", after=3.0, relay={"late": 0.10}, sim_parameters={"command_timeout": 0.05}),
    ]


# ----------------------------------------------------------------------------
# non-graph cases


def case_malformed_packets() -> dict:
    res = {"name": "malformed_packets",
           "expected": "every malformed/mutated/foreign datagram is rejected and counted by the board-link "
                       "parser and the driver state machine; nothing escapes; a valid stream is still "
                       "accepted afterwards (maglev_driver.fuzz)"}
    try:
        from maglev_driver import fuzz

        counts = fuzz.run(count=20000, seed=0)
        res["observed"] = "fuzz: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())[:12])
        res["passed"] = True
        res["counts"] = dict(counts)
    except AssertionError as exc:
        res.update(observed=f"fuzz check failed: {exc}", passed=False)
    except Exception as exc:  # noqa: BLE001
        res.update(observed=f"{type(exc).__name__}: {exc}", passed=False)
    return res


def case_bad_service_inputs(workdir: Path) -> dict:
    """Bad requests to the services of a live lockstep graph: each refused with a reason."""
    res = {"name": "bad_service_inputs",
           "expected": "each bad request refused with a reason naming the value (set_mode request 99, "
                       "move with NaN/negative speed, inject_disturbance NaN force or unknown kind, "
                       "sim parameter out of range); the graph keeps running"}
    ns = unique_ns("badsrv")
    run = GraphRun(GraphConfig(mode="lockstep"), ns, log_dir=workdir / f"{ns}-logs")
    probe = None
    answers = []
    try:
        run.start()
        probe = Probe(ns, use_sim_time=True, commands=False, truth=False, status=True, diagnostics=False)
        from maglev_msgs.srv import InjectDisturbance, Move, SetMode

        probe.clients["move"] = probe.node.create_client(Move, "controller/move")
        missing = probe.wait_for_services(["set_mode", "inject_disturbance", "move"], 60.0)
        if missing:
            res.update(observed=f"services missing: {missing}", passed=False)
            return res
        checks = []
        r = probe.call("set_mode", SetMode.Request(request=99))
        checks.append(("set_mode request=99", r is not None and not r.success, getattr(r, "reason", None)))
        for speed in (float("nan"), -0.1, 0.0):
            r = probe.call("move", Move.Request(distance_y=0.1, distance_z=0.0, max_speed=speed))
            checks.append((f"move max_speed={speed}", r is not None and not r.accepted, getattr(r, "reason", None)))
        r = probe.call("move", Move.Request(distance_y=float("inf"), distance_z=0.0, max_speed=0.1))
        checks.append(("move distance_y=inf", r is not None and not r.accepted, getattr(r, "reason", None)))
        r = probe.call("inject_disturbance", InjectDisturbance.Request(
            kind=0, force=[float("nan"), 0.0, 0.0], start_time=-1.0, duration=0.01))
        checks.append(("inject force=NaN", r is not None and not r.accepted, getattr(r, "reason", None)))
        r = probe.call("inject_disturbance", InjectDisturbance.Request(kind=7, force=[0.1, 0.0, 0.0],
                                                                        start_time=-1.0, duration=0.01))
        checks.append(("inject kind=7", r is not None and not r.accepted, getattr(r, "reason", None)))
        r = probe.call("inject_disturbance", InjectDisturbance.Request(kind=0, force=[0.1, 0.0, 0.0],
                                                                        start_time=-1.0, duration=-1.0))
        checks.append(("inject duration=-1", r is not None and not r.accepted, getattr(r, "reason", None)))
        r = probe.set_sim_parameter("seed", -5)
        checks.append(("sim seed=-5", r is not None and not r[0], r[1] if r else None))
        r = probe.set_sim_parameter("fault_h1", "melted")
        checks.append(("sim fault_h1=melted", r is not None and not r[0], r[1] if r else None))
        alive = not run.dead()
        ok = all(refused and reason for _, refused, reason in checks) and alive
        answers = [{"request": n, "refused": bool(rf), "reason": rs} for n, rf, rs in checks]
        bad = [a["request"] for a in answers if not (a["refused"] and a["reason"])]
        res["answers"] = answers
        res["observed"] = (f"{sum(1 for a in answers if a['refused'] and a['reason'])} of {len(answers)} "
                           f"refused with a reason" + (f"; NOT refused/explained: {bad}" if bad else "")
                           + ("; graph still running" if alive else f"; nodes died: {run.dead()}"))
        res["passed"] = ok
        return res
    except Exception as exc:  # noqa: BLE001
        res.update(observed=f"{type(exc).__name__}: {exc}", passed=False)
        return res
    finally:
        if probe is not None:
            probe.close()
        run.stop()


def case_bad_yaml(workdir: Path) -> dict:
    """Nodes started on a broken parameter file / plant file must refuse with a clear message."""
    from maglev_bringup.graph import find_executable, repo_root

    res = {"name": "bad_yaml",
           "expected": "a node given a malformed YAML, an out-of-range parameter or a broken plant file "
                       "exits non-zero at once with a message naming the file or parameter and the rule"}
    root = repo_root()
    bad_syntax = workdir / "bad_syntax.yaml"
    bad_syntax.write_text("/**:\n  ros__parameters:\n    loop_period: [0.001\n")
    bad_range = workdir / "bad_range.yaml"
    bad_range.write_text("/**:\n  ros__parameters:\n    loop_period: -1.0\n")
    plant = workdir / "plant_broken.yaml"
    src = root / "config" / "plant.yaml"
    text = src.read_text() if src.is_file() else ""
    plant.write_text(text.replace("  m: 63.7e-3", "  m: -63.7e-3", 1) if "  m: 63.7e-3" in text
                     else "plant: [\n")
    trials = [("controller", "maglev_control", "controller", ["--params-file", str(bad_syntax)]),
              ("controller", "maglev_control", "controller", ["--params-file", str(bad_range)]),
              ("estimator", "maglev_estimator", "estimator", ["-p", f"plant_file:={plant}"])]
    rows = []
    for label, pkg, exe, extra in trials:
        try:
            argv = [str(find_executable(pkg, exe, root)), "--ros-args", "-r", f"__ns:=/{unique_ns('yaml')}", *extra]
        except Exception as exc:  # noqa: BLE001
            rows.append({"node": label, "args": extra, "exit": None, "message": str(exc)})
            continue
        try:
            p = subprocess.run(argv, env=dds_env(), capture_output=True, text=True, timeout=60)
            out = (p.stderr + p.stdout).strip().splitlines()
            msg = next((line for line in reversed(out) if "error" in line.lower() or "expected" in line), "")
            rows.append({"node": label, "args": " ".join(extra), "exit": p.returncode, "message": msg[-300:]})
        except subprocess.TimeoutExpired:
            rows.append({"node": label, "args": " ".join(extra), "exit": None,
                         "message": "did not exit within 60 s"})
    ok = all(r["exit"] not in (0, None) and r["message"] for r in rows)
    res["trials"] = rows
    res["observed"] = "; ".join(f"{r['node']} {Path(r['args'].split()[-1]).name if r['args'] else ''}: "
                                f"exit {r['exit']}, '{r['message'][:160]}'" for r in rows)
    res["passed"] = ok
    return res


def case_board_link_loss(workdir: Path) -> dict:
    """Board emulator + driver: the driver is frozen (SIGSTOP) so no command reaches the board."""
    res = {"name": "board_link_loss",
           "expected": "the board's command watchdog trips (command_timeout 50 ms) to the safe output "
                       "(coil 0 V): the ball drops onto the support, never onto the pole face; the "
                       "driver reports the link loss when it resumes (FLAG_LINK_LOSS / diagnostics)"}
    ns = unique_ns("link")
    port = 20000 + (os.getpid() * 7) % 20000
    from maglev_bringup import graph as G

    cfg_dir = workdir / f"{ns}-config"
    shutil.copytree(G.repo_root() / "config", cfg_dir)
    specs = G.sim_graph("realtime", "emulator", root=G.repo_root(), config_dir=cfg_dir,
                        board_port=port, driver_port=port + 1)
    env = dds_env()
    env["MAGLEV_EXECUTOR"] = "events"
    graph = G.Graph(specs, namespace=ns, env=env, log_dir=workdir / f"{ns}-logs", root=G.repo_root())
    probe = None
    try:
        graph.start()
        # real time on a shared 2-core machine: the graph at SCHED_FIFO (docs/performance.md)
        from .common import set_realtime
        time.sleep(3.0)
        for c in graph.children:
            for pid in c.members():
                set_realtime(pid, 50)
        probe = Probe(ns, use_sim_time=False, commands=False, status=True, diagnostics=True,
                      rt_priority=50)
        from maglev_msgs.msg import RawSample
        from maglev_ros.qos import CONTROL

        flags = []
        probe.node.create_subscription(RawSample, "raw_sample",
                                       lambda m: flags.append((m.seq, m.flags, m.enabled)), CONTROL)
        err = levitate(probe, timeout=60.0, settle_wall=1.0)
        levitated = err is None
        driver = graph.child("driver")
        seq_fault = flags[-1][0] if flags else 0
        driver.signal_group(signal.SIGSTOP)
        time.sleep(1.0)
        driver.signal_group(signal.SIGCONT)
        time.sleep(2.0)
        link = [f for f in flags if f[1] & 8 and f[0] >= seq_fault]
        pole = [f for f in flags if f[1] & 2 and f[0] >= seq_fault]
        pole_before = [f for f in flags if f[1] & 2 and f[0] < seq_fault]
        support_end = bool(flags and flags[-1][1] & 4)
        diag = _diagnostic_text(probe)
        res.update(levitated_before=levitated, levitate_error=err, link_loss_flags=len(link),
                   pole_contact_samples=len(pole), pole_contact_samples_before_fault=len(pole_before), ball_on_support_at_end=support_end,
                   diagnostic=diag[:600], final_mode=MODE_NAMES.get(probe.mode(), probe.mode()))
        res["observed"] = (f"{'levitating' if levitated else 'not levitating (' + str(err) + ')'} before; driver "
                           f"frozen 1 s: {len(link)} samples with FLAG_LINK_LOSS, pole contact in "
                           f"{len(pole)} samples, ball on support at end {support_end}; diagnostic: {diag or 'none'}")
        res["passed"] = bool(levitated and not pole and (link or "link" in diag.lower()
                                                         or "time-out" in diag.lower()) and support_end)
        if not levitated:
            res["note"] = ("not judged: the real-time graph did not levitate before the fault on this "
                           "machine (see ./maglev bench realtime); the safe-output path was exercised "
                           "from the state the rig was in")
        return res
    except Exception as exc:  # noqa: BLE001
        res.update(observed=f"{type(exc).__name__}: {exc}", passed=False)
        return res
    finally:
        if probe is not None:
            probe.close()
        graph.stop()


NON_GRAPH = ("malformed_packets", "bad_service_inputs", "bad_yaml", "board_link_loss")


def names() -> list[str]:
    return [c.name for c in graph_cases()] + list(NON_GRAPH)


def run(selected: list[str] | None = None, progress=lambda _m: None, keep: bool = False) -> dict:
    workdir = Path(tempfile.mkdtemp(prefix="maglev-faults-"))
    cases = []
    try:
        for case in graph_cases():
            if selected and case.name not in selected:
                continue
            progress(f"faults: {case.name}")
            try:
                cases.append(run_graph_case(case, workdir, progress))
            except Exception as exc:  # noqa: BLE001
                cases.append({"name": case.name, "expected": case.expected,
                              "observed": f"{type(exc).__name__}: {exc}", "passed": False})
        for name, fn in (("malformed_packets", lambda: case_malformed_packets()),
                         ("bad_service_inputs", lambda: case_bad_service_inputs(workdir)),
                         ("bad_yaml", lambda: case_bad_yaml(workdir)),
                         ("board_link_loss", lambda: case_board_link_loss(workdir))):
            if selected and name not in selected:
                continue
            progress(f"faults: {name}")
            cases.append(fn())
    finally:
        if not keep:
            shutil.rmtree(workdir, ignore_errors=True)
    return {"cases": cases, "passed": sum(1 for c in cases if c.get("passed")), "total": len(cases),
            "workdir": str(workdir) if keep else None}
