"""Fault injection against the running graph (``./maglev faults``).

Every graph case runs the simulated rig in **lockstep** (deterministic: the
outcome does not depend on the machine's load) with the recorder on, lifts
the ball off (``controller/set_mode``), lets it settle, injects the fault and
follows the rig for ``after`` simulated seconds. The graph under test is the
real graph: faults are injected by killing a node or through the ``sim``
node's own parameters (sensor faults ``fault_*``; link faults
``sample_loss_fraction``, ``late_command_fraction``, see
:mod:`maglev_sim.command_link`), never by a process standing between nodes.
Then the graph is stopped (SIGINT: the recorder closes its bag) and every
check of the case is computed from the data, none set by hand:

``injected``    the fault was applied (the parameter update was accepted);
``pole``        the ball never touched the pole face (``ground_truth.pole_contact``);
``outcome``     levitation went on (|x| <= 1 mm after the fault, mode
                LEVITATE, ball off the support), or, where it cannot go on, a
                controlled landing (the controller passed through LANDING and
                the ball ends on the support), or the rig's safe output (the
                ball ends on the support with the coil current gone);
``data``        nothing recorded before the fault is lost: the bag's
                ``raw_sample`` seqs are contiguous from its first one to the
                seq at the fault (for the killed recorder: it loses at most
                the last ``chunk_period`` (0.5 s) and one writer poll before
                the kill, docs/recording.md; the check allows 1.5 s);
``effect``      the fault shows in the recorded samples: the lost fraction of
                seqs, the fraction of ``FLAG_LATE_COMMAND`` samples, the command
                watchdog's safe output (0 V, power stage off, ``FLAG_LINK_LOSS``
                exactly ``command_watchdog_periods`` + 1 periods after the last
                command);
``diagnostic``  the diagnostic the case expects (the controller's fault text, a
                WARN/ERROR on ``/diagnostics`` or the entry script's report) is seen.

Non-graph cases: malformed board packets (:mod:`maglev_driver.fuzz`), bad
service inputs (refused with a reason, the graph keeps running), bad YAML (a
node refuses to start with a message naming the parameter), board link loss
(board emulator + driver in real time).

Each case is a dict ``name``, ``expected``, ``observed``, ``passed`` (+ details,
``checks``: name -> passed).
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

from .common import dds_env, unique_ns
from .graphrun import GraphConfig, GraphRun, levitate
from maglev_bringup.graph import RigClient

MODE_IDLE, MODE_LIFTOFF, MODE_LEVITATE, MODE_LANDING, MODE_ESTOP, MODE_FAULT = range(6)
MODE_NAMES = {0: "IDLE", 1: "LIFTOFF", 2: "LEVITATE", 3: "LANDING", 4: "ESTOP", 5: "FAULT"}
X_BOUND = 1.0e-3        # m, |x| bound of "levitation went on"
GAP0 = 5.0e-3           # m, nominal gap X1 (pole face at x = -GAP0)
CURRENT_OFF = 0.05      # A, |i| below this: the coil is off
FLAG_POLE_CONTACT, FLAG_ON_SUPPORT, FLAG_LINK_LOSS, FLAG_LATE_COMMAND = 2, 4, 8, 16
#: s (wall), lockstep wait for a command once no node answers any more (the sim's
#: command_timeout): each such period is a missed period whatever the wait, so a short one
#: only makes the dead-node phase take less wall time. Set at the kill only: before it the
#: sim keeps its own command_timeout (0.5 s), since a short wait on a starved machine
#: (load 37 on 2 cores: 17 lockstep steps/s) let 20 slow answers in a row trip the sim's
#: command watchdog during the lift-off, a fault the case did not inject
DEAD_NODE_COMMAND_TIMEOUT = 0.01


# ----------------------------------------------------------------------------
# one graph case


@dataclass
class Case:
    name: str
    expected: str
    inject: Callable[["Context"], tuple[str, bool]]   # does the fault: (what it did, accepted)
    outcome: str = "continue_or_land"   # continue | land | continue_or_land | safe_output
    after: float = 3.0                  # s sim time followed after the fault
    diagnostic: tuple[str, ...] = ()    # lower-case texts; the diagnostics must contain one
    effect: dict = field(default_factory=dict)   # {"sample_loss": F} | {"late": F} | {"watchdog": True}
    sim_parameters: dict = field(default_factory=dict)
    check_data: bool = True
    wall_budget: float = 150.0


class Context:
    def __init__(self, run: GraphRun, probe: RigClient, workdir: Path):
        self.run = run
        self.probe = probe
        self.workdir = workdir
        self.notes: dict[str, Any] = {}

    def sim_time(self) -> float:
        return self.probe.sim_time()

    def kill(self, name: str) -> tuple[str, bool]:
        child = self.run.graph.child(name)
        child.signal_group(signal.SIGKILL)
        self.notes["killed_at_wall"] = time.time()
        return f"SIGKILL to {name} (pid {child.pid})", True

    def sim_param(self, name: str, value) -> tuple[str, bool]:
        r = self.probe.set_sim_parameter(name, value)
        if r is None:
            return f"sim parameter {name} = {value!r}: no answer", False
        ok, reason = r
        return f"sim parameter {name} = {value!r}: " + ("set" if ok else f"refused ({reason})"), ok


def _bag_samples(bag: Path, ns: str) -> tuple[dict[str, np.ndarray] | None, str | None]:
    """The bag's raw_sample stream: seq, receive stamp (ns), flags, coil_voltage, enabled."""
    try:
        from maglev_analysis import bagio, bagtools

        bagtools.recover(bag)  # a killed recorder's last file: its complete chunks (no-op otherwise)
        rows = [(int(m.seq), int(stamp), int(m.flags), float(m.coil_voltage), bool(m.enabled))
                for _topic, stamp, m in bagio.read_messages(bag, [f"/{ns}/raw_sample"])]
    except Exception as exc:  # noqa: BLE001
        return None, f"{type(exc).__name__}: {exc}"
    if not rows:
        return None, "no raw_sample"
    a = np.array(rows, dtype=float)
    order = np.argsort(a[:, 0], kind="stable")
    a = a[order]
    return {"seq": a[:, 0].astype(np.int64), "stamp": a[:, 1], "flags": a[:, 2].astype(np.int64),
            "coil_voltage": a[:, 3], "enabled": a[:, 4].astype(bool)}, None


def _diagnostic_text(probe: RigClient, dead=(), skip: tuple = ()) -> str:
    texts = [f"entry script: {c.name} exited with status {c.returncode}" for c in dead]
    st = probe.last_status
    if st is not None and list(st.faults):
        texts.append("controller: " + "; ".join(st.faults[-3:]))
    for name, (level, message) in probe.diag_messages.items():
        if level >= 1 and message and not any(s in name for s in skip):
            texts.append(f"{name.split('/')[-1]}: {message}")
    return " | ".join(texts)


def _recorder_topic(values: dict, topic: str) -> dict[str, int]:
    """The recorder's per-topic counters ``received``, ``dropped``, ``gaps`` from its diagnostics."""
    out = {}
    for item in str(values.get(f"topic {topic}", "")).split():
        key, _, val = item.partition("=")
        try:
            out[key] = int(val)
        except ValueError:
            pass
    return out


def _binomial_ok(k: int, n: int, p: float, sigmas: float = 5.0) -> bool:
    """``k`` events in ``n`` trials is consistent with probability ``p`` (within ``sigmas``)."""
    return n > 0 and abs(k - p * n) <= sigmas * math.sqrt(max(n * p * (1.0 - p), 1.0)) + 1.0


def _effect(case: Case, bag: dict | None, seq_fault: int, probe: RigClient) -> tuple[bool | None, str]:
    """Check that the fault shows in the recorded samples; (ok or None when not applicable, text)."""
    if not case.effect:
        return None, ""
    if bag is None:
        return False, "bag not readable"
    seq, flags = bag["seq"], bag["flags"]
    after = seq > seq_fault
    sim = probe.diag("simulator")
    if "sample_loss" in case.effect:
        # a sample the sim did not publish was answered by no one: the next one carries
        # FLAG_LATE_COMMAND. A sample published but not recorded (the recorder's reader fell
        # behind the publisher's history) does not: those are counted apart.
        p = case.effect["sample_loss"]
        s = np.unique(seq[after])
        if s.size < 2:
            return False, "no samples recorded after the fault"
        present = np.isin(np.arange(s[0], s[-1] + 1), s)
        missing = np.flatnonzero(~present) + s[0]
        if missing.size == 0:
            return False, f"no raw_sample seq missing in {s[-1] - s[0] + 1} after the fault"
        late_of = dict(zip(seq.tolist(), ((flags & FLAG_LATE_COMMAND) != 0).tolist()))
        at_sim = 0
        run_start = 0
        for j in range(1, missing.size + 1):       # runs of consecutive missing seqs
            if j == missing.size or missing[j] != missing[j - 1] + 1:
                nxt = int(missing[j - 1]) + 1
                if late_of.get(nxt, True):
                    at_sim += j - run_start
                run_start = j
        span = int(s[-1] - missing[0] + 1)           # from the first loss on
        ok = _binomial_ok(at_sim, span, p)
        return ok, (f"{missing.size} of {span} raw_sample seqs missing in the bag after the fault, "
                    f"{at_sim} of them lost at the sim (the next sample flagged late: "
                    f"{100 * at_sim / span:.1f} %, injected {100 * p:g} %), {missing.size - at_sim} "
                    f"lost on the way to the recorder; sim lost_samples {sim.get('lost_samples', '?')}")
    if "late" in case.effect:
        # injected late commands flag the next sample FLAG_LATE_COMMAND; so do the sim's own
        # lockstep time-outs (a command arriving after command_timeout: the sim's late_commands)
        p = case.effect["late"]
        f = flags[after]
        late = int(np.count_nonzero(f & FLAG_LATE_COMMAND))
        first = int(np.argmax(f & FLAG_LATE_COMMAND)) if late else len(f)
        n = len(f) - first
        genuine = int(sim.get("late_commands", "0") or 0)
        tol = 5.0 * math.sqrt(max(n * p * (1.0 - p), 1.0)) + 1.0
        ok = late > 0 and p * n - tol <= late <= p * n + tol + genuine
        return ok, (f"{late} of {n} samples after the fault flagged FLAG_LATE_COMMAND "
                    f"({100 * late / max(n, 1):.1f} %, injected {100 * p:g} %, plus up to {genuine} "
                    f"commands the sim saw arrive after its command_timeout); sim "
                    f"injected_late_commands {sim.get('injected_late_commands', '?')}")
    if case.effect.get("watchdog"):
        link = np.flatnonzero(after & ((flags & FLAG_LINK_LOSS) != 0))
        if link.size == 0:
            return False, "no FLAG_LINK_LOSS sample after the fault: the command watchdog did not trip"
        i_trip = int(link[0])
        fresh = np.flatnonzero((seq < seq[i_trip]) & ((flags & FLAG_LATE_COMMAND) == 0))
        n_wd = int(sim.get("command_watchdog_periods", "0") or 0)
        periods = int(seq[i_trip] - seq[fresh[-1]]) if fresh.size else -1
        safe = bag["coil_voltage"][i_trip:]
        en = bag["enabled"][i_trip:]
        latched = bool(np.all(flags[i_trip:] & FLAG_LINK_LOSS))
        ok = (periods == n_wd + 1 and bool(np.all(safe == 0.0)) and not bool(en.any()) and latched)
        return ok, (f"command watchdog: last fresh command applied at seq {seq[fresh[-1]] if fresh.size else '?'}, "
                    f"held {periods - 1} periods (command_watchdog_periods {n_wd}), safe output from seq "
                    f"{seq[i_trip]} on: {len(safe)} samples at {np.abs(safe).max():g} V, power stage "
                    f"{'on in some' if en.any() else 'off in all'}, FLAG_LINK_LOSS "
                    f"{'latched' if latched else 'NOT latched'}")
    return False, f"unknown effect {case.effect}"


def run_graph_case(case: Case, workdir: Path, progress=lambda _m: None) -> dict:
    ns = unique_ns("fault")
    bag_path = workdir / ns
    cfg = GraphConfig(mode="lockstep", record=True, bag_dir=str(bag_path),
                      sim_parameters=dict(case.sim_parameters))
    res: dict = {"name": case.name, "expected": case.expected}
    run = GraphRun(cfg, ns, log_dir=workdir / f"{ns}-logs")
    probe = None
    deadline = time.monotonic() + case.wall_budget
    try:
        run.start()
        probe = RigClient(ns, use_sim_time=True, estimates=False)
        err = levitate(probe, timeout=90.0, settle_wall=0.0)
        if err:
            res.update(observed=f"could not levitate before the fault: {err}", passed=False,
                       checks={"levitated_before": False})
            return res
        ctx = Context(run, probe, workdir)
        t_lev = ctx.sim_time()
        probe.wait_for(lambda: ctx.sim_time() >= t_lev + 1.0, 60.0)
        t_fault = ctx.sim_time()
        seq_fault = probe.latest_seq()
        modes_before = len(probe.modes)
        injected, injected_ok = case.inject(ctx)
        res["injected"] = injected
        res["t_fault"] = round(t_fault, 3)
        progress(f"faults: {case.name}: {injected}")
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
        gt = probe.truth()      # rows [t, seq, state(11), force(3), pole, support, stamp]
        T, X, I, POLE, SUPPORT = 0, 2, 2 + 6, 16, 17
        modes = [MODE_NAMES.get(m, str(m)) for _, m in probe.modes[modes_before:]]
        after = gt[gt[:, T] >= t_fault] if gt.size else gt
        followed = round(float(after[-1, T]) - t_fault, 3) if after.size else 0.0
        touched = bool(gt.size and gt[:, POLE].any())
        final_mode = probe.mode()
        on_support = bool(after.size and after[-1, SUPPORT])
        i_end = float(after[-1, I]) if after.size else math.nan
        max_x = float(np.abs(after[:, X]).max()) if after.size else math.nan
        min_gap = float((GAP0 + after[:, X]).min()) if after.size else math.nan
        dead = run.graph.check()
        diag = _diagnostic_text(probe, dead)
        res.update({"modes_after_fault": modes, "final_mode": MODE_NAMES.get(final_mode, final_mode),
                    "touched_pole_face": touched, "ball_on_support_at_end": on_support,
                    "coil_current_at_end_a": i_end, "max_abs_x_after_fault_m": max_x, "min_gap_m": min_gap,
                    "sim_time_followed_s": followed, "diagnostic": diag[:800],
                    "sim_diagnostics": probe.diag("simulator")})
        rec_diag = probe.diag(": recorder")
    finally:
        if probe is not None:
            probe.close()
        res["exit_codes"] = run.stop()
    # the recorded data
    bag, bag_err = _bag_samples(bag_path, ns) if (case.check_data or case.effect) else (None, None)
    if not case.check_data:
        data_ok, res["data"] = True, "not checked"
    elif bag is None:
        data_ok, res["data"] = False, f"bag not readable: {bag_err}"
    else:
        seqs = bag["seq"]
        pre = seqs[seqs <= seq_fault]
        missing_pre = int(pre[-1] - pre[0] + 1 - np.unique(pre).size) if pre.size else 0
        gaps_post = int(np.count_nonzero(np.diff(seqs[seqs >= seq_fault]) != 1))
        # what the recorder itself counted for raw_sample (its last /diagnostics): messages it
        # took but lost (dropped) and seqs that never reached it (gaps: the publisher's
        # KEEP_LAST history overwritten while the recorder's reader lagged behind)
        rec_topic = _recorder_topic(rec_diag, f"/{ns}/raw_sample")
        rec_dropped = rec_topic.get("dropped")
        accounted = rec_dropped == 0 and missing_pre <= rec_topic.get("gaps", -1)
        upstream = (f"{missing_pre} seqs before the fault never reached the recorder (it counted "
                    f"{rec_topic.get('gaps', '?')} upstream gaps, dropped {rec_dropped}: not a loss of "
                    f"recorded data)" if missing_pre and accounted else
                    f"{missing_pre} seqs before the fault missing, NOT accounted for by the recorder "
                    f"(dropped {rec_dropped}, upstream gaps {rec_topic.get('gaps', '?')})" if missing_pre
                    else "contiguous up to the fault")
        res["missing_before_fault"] = missing_pre
        if case.name == "kill_recorder":
            # what the recorder may lose: the chunk in progress, at most the last chunk_period
            # (0.5 s, of wall time or of receive time, whichever ends it first) and one writer
            # poll before the kill (docs/recording.md); allowed: 1.5 s, judged on the bag's
            # receive stamps (sim time in lockstep)
            lost = max(0.0, t_fault - bag["stamp"][-1] / 1e9)
            data_ok = (missing_pre == 0 or accounted) and lost <= 1.5
            res["data"] = (f"bag {'intact' if data_ok else 'NOT intact'}: readable, raw_sample seq "
                           f"{seqs[0]}..{seqs[-1]}, {upstream}; the last {lost:.2f} s (sim) before the "
                           f"kill lost (allowed: 1.5 s; the recorder's chunk_period is 0.5 s)")
        else:
            data_ok = (missing_pre == 0 or accounted) and bool(pre.size) and int(seqs[-1]) >= seq_fault
            res["data"] = (f"bag {'intact' if data_ok else 'NOT intact'}: readable, raw_sample seq "
                           f"{seqs[0]}..{seqs[-1]}, {upstream} (seq {seq_fault}), {gaps_post} gaps after")
    effect_ok, res["effect"] = _effect(case, bag, seq_fault, probe)
    # the verdict: each check computed from the data above
    levitating = final_mode == MODE_LEVITATE and max_x <= X_BOUND and not on_support
    landed = "LANDING" in modes and on_support
    safe = on_support and abs(i_end) < CURRENT_OFF
    outcome_ok = {"continue": levitating, "land": landed, "continue_or_land": levitating or landed,
                  "safe_output": safe}[case.outcome]
    low = diag.lower()
    diag_seen = next((d for d in case.diagnostic if d in low), None)
    checks = {"injected": bool(injected_ok), "pole_never_touched": not touched, "outcome": bool(outcome_ok),
              "data_kept": bool(data_ok), "diagnostic": diag_seen is not None or not case.diagnostic,
              "followed": followed >= 0.9 * case.after}
    if effect_ok is not None:
        checks["effect"] = bool(effect_ok)
    res["checks"] = checks
    res["data_kept"] = bool(data_ok)
    res["passed"] = all(checks.values())
    what = ("levitation went on" if levitating else
            "controlled landing" if landed else
            "safe output: ball on the support, coil off" if safe else
            f"neither levitating nor landed (final mode {res.get('final_mode')}, ball on support {on_support})")
    if levitating and case.outcome == "safe_output":
        what += " (the rig did NOT go to its safe output)"
    parts = [what + f" (modes after the fault: {' > '.join(modes) or 'unchanged'}, "
                    f"coil current at the end {i_end:.3f} A)",
             f"|x| max {max_x * 1e3:.2f} mm after the fault (min gap {min_gap * 1e3:.2f} mm, "
             f"{followed:.2f} s sim followed)",
             f"pole face {'TOUCHED' if touched else 'never touched'}",
             res["data"]]
    sim = res.get("sim_diagnostics") or {}
    if sim.get("watchdog_state"):
        parts.append(f"rig command watchdog {sim['watchdog_state']} ({sim.get('watchdog_trips', '?')} trips, "
                     f"{sim.get('safe_output_periods', '?')} periods at the safe output)")
    if res.get("effect"):
        parts.append(res["effect"])
    if not injected_ok:
        parts.append(f"injection FAILED: {res.get('injected')}")
    if case.diagnostic:
        parts.append(f"diagnostic '{diag_seen}' seen" if diag_seen else
                     f"expected diagnostic ({' / '.join(case.diagnostic)}) NOT seen")
    parts.append(f"diagnostics: {diag[:400] or 'none'}")
    if res.get("stalled"):
        parts.append(res["stalled"])
    res["observed"] = "; ".join(parts)
    return res


# ----------------------------------------------------------------------------
# the graph cases


def _kill(name, on_command_path: bool = True):
    """Kill ``name``. On the command path (estimator, controller) no one answers the sim's
    samples any more: the lockstep wait per period is shortened (DEAD_NODE_COMMAND_TIMEOUT)."""
    def inject(ctx: Context) -> tuple[str, bool]:
        text, ok = ctx.kill(name)
        if not on_command_path:
            return text, ok
        t2, ok2 = ctx.sim_param("command_timeout", DEAD_NODE_COMMAND_TIMEOUT)
        return f"{text}; {t2} (wall wait per unanswered lockstep period)", ok and ok2
    return inject


def _param(name, value):
    return lambda ctx: ctx.sim_param(name, value)


def graph_cases() -> list[Case]:
    return [
        Case("kill_estimator", "no estimates, so no commands: the controller's watchdog reports it "
             "and lands / cuts the coil, the rig's command watchdog goes to the safe output; the ball "
             "ends on the support; pole never touched; bag intact; diagnostic 'no state_estimate'",
             _kill("estimator"), outcome="land", after=3.0, diagnostic=("no state_estimate",)),
        Case("kill_controller", "no one computes commands: the rig's command watchdog (50 periods, as "
             "the board's 50 ms) puts the coil to its safe output (0 V, power stage off, sliders "
             "stopped, FLAG_LINK_LOSS): the ball drops onto the support without touching the pole; "
             "bag intact; the sim reports the trip", _kill("controller"), outcome="safe_output",
             after=2.0, diagnostic=("command watchdog tripped",), effect={"watchdog": True}),
        Case("kill_recorder", "levitation goes on; the bag stays readable and loses at most the last "
             "chunk_period (0.5 s) before the kill; the entry script reports the exit",
             _kill("recorder", on_command_path=False), outcome="continue", after=2.0, diagnostic=("recorder exited",)),
        Case("hall_stuck", "estimator flags h1 stuck; levitation goes on without it or lands in a "
             "controlled way; pole never touched", _param("fault_h1", "stuck"), after=4.0,
             diagnostic=("h1 stuck",)),
        Case("hall_saturated", "estimator flags h1 saturated; continue or controlled landing; pole "
             "never touched", _param("fault_h1", "saturated"), after=4.0, diagnostic=("h1 saturated",)),
        Case("hall_open", "estimator flags h1 open (disconnected); continue or controlled landing; "
             "pole never touched", _param("fault_h1", "open"), after=4.0,
             diagnostic=("h1 disconnected", "h1 open")),
        Case("current_open", "estimator flags the current sensor open; controlled landing (or continue "
             "on the Hall sensors); pole never touched", _param("fault_current", "open"), after=4.0,
             diagnostic=("current disconnected", "current open")),
        Case("sample_loss_5pct", "the sim publishes 95 % of its raw samples (sample_loss_fraction "
             "0.05; each lost period holds the last command): levitation goes on (|x| <= 1 mm); ~5 % "
             "of the seqs missing in the bag; the loss is diagnosed",
             _param("sample_loss_fraction", 0.05), outcome="continue", after=3.0,
             diagnostic=("seq gap", "lost upstream", "late or missing commands"),
             effect={"sample_loss": 0.05}),
        Case("sample_loss_30pct", "30 % of raw samples lost (sample_loss_fraction 0.30): levitation "
             "goes on or a controlled landing; pole never touched; ~30 % of the seqs missing in the "
             "bag; diagnostic (seq gaps / missing commands)", _param("sample_loss_fraction", 0.30),
             after=3.0, diagnostic=("seq gap", "lost upstream", "late or missing commands"),
             effect={"sample_loss": 0.30}),
        Case("late_commands", "10 % of commands miss their tick (late_command_fraction 0.10: the "
             "previous command is held over that period): levitation goes on; ~10 % of the samples "
             "flagged FLAG_LATE_COMMAND; the sim reports late commands",
             _param("late_command_fraction", 0.10), outcome="continue", after=3.0,
             diagnostic=("late or missing commands",), effect={"late": 0.10}),
    ]


# ----------------------------------------------------------------------------
# non-graph cases


def case_malformed_packets(count: int = 20000) -> dict:
    """The board-link parser and the driver's state machine under ``count`` fuzzed datagrams
    (:func:`maglev_driver.fuzz.run`: it raises on the first datagram not counted exactly once,
    a non-finite value escaping, a seq moving back without a resync). Passed is computed from
    its counts: every datagram accounted for, every foreign one and every command (wrong
    type) rejected, and the valid stream accepted again afterwards."""
    res = {"name": "malformed_packets",
           "expected": "every malformed/mutated/foreign datagram is rejected and counted by the board-link "
                       "parser and the driver state machine; nothing escapes; a valid stream is still "
                       "accepted afterwards (maglev_driver.fuzz)"}
    try:
        from maglev_driver import fuzz

        counts = dict(fuzz.run(count=count, seed=0))
    except AssertionError as exc:
        res.update(observed=f"fuzz check failed: {exc}", passed=False)
        return res
    except Exception as exc:  # noqa: BLE001 - FuzzFailure and anything else: a failed case
        res.update(observed=f"{type(exc).__name__}: {exc}", passed=False)
        return res
    rejected = {k[len("rejected_"):]: v for k, v in counts.items() if k.startswith("rejected_")}
    dropped = sum(counts.get(k, 0) for k in ("stale", "duplicates", "out_of_order"))
    accounted = sum(rejected.values()) + counts.get("accepted", 0) + dropped
    checks = {
        "every datagram accounted (count + 2 valid after)": accounted == count + 2,
        "every foreign-source datagram rejected": rejected.get("foreign_source", 0) == counts.get("foreign", 0),
        "every command datagram rejected (bad_type)": rejected.get("bad_type", 0) >= counts.get("command", 0),
        "malformed ones rejected": sum(rejected.values()) > counts.get("mutated", 0) // 2,
        "valid samples accepted": counts.get("accepted", 0) >= 2,
    }
    res["counts"] = counts
    res["checks"] = checks
    res["passed"] = all(checks.values())
    res["observed"] = (f"fuzz, {count} datagrams: {accounted} accounted, {sum(rejected.values())} rejected ("
                       + ", ".join(f"{k} {v}" for k, v in sorted(rejected.items())) + f"), "
                       f"{counts.get('accepted', 0)} accepted, {dropped} dropped by sequencing "
                       f"(stale/duplicate/out of order), {counts.get('resyncs', 0)} resyncs; "
                       + "; ".join(f"{k}: {'yes' if v else 'NO'}" for k, v in checks.items()))
    return res


def case_bad_service_inputs(workdir: Path) -> dict:
    """Bad requests to the services of a live lockstep graph, the ball levitating (so that a move
    is refused for its value, not for the mode): each refused with a reason; nothing moves."""
    res = {"name": "bad_service_inputs",
           "expected": "the ball levitating, each bad request refused with a reason naming the value "
                       "(set_mode request 99, move with NaN/negative/zero speed or an infinite or "
                       "5 m distance, inject_disturbance NaN force or unknown kind, sim parameters out "
                       "of range: seed, fault_h1, sample_loss_fraction, late_command_fraction, "
                       "command_watchdog_periods); still levitating (no move was accepted), the "
                       "graph keeps running"}
    ns = unique_ns("badsrv")
    run = GraphRun(GraphConfig(mode="lockstep"), ns, log_dir=workdir / f"{ns}-logs")
    probe = None
    answers = []
    try:
        run.start()
        probe = RigClient(ns, use_sim_time=True, truth=False, estimates=False)
        from maglev_msgs.srv import InjectDisturbance, Move, SetMode

        missing = probe.wait_for_services(["set_mode", "inject_disturbance", "move"], 60.0)
        if missing:
            res.update(observed=f"services missing: {missing}", passed=False)
            return res
        err = levitate(probe, timeout=60.0, settle_wall=0.5)
        if err:
            res.update(observed=f"lift-off before the requests: {err}", passed=False)
            return res
        checks = []

        def move_check(name: str, field_name: str, **request) -> None:
            r = probe.call("move", Move.Request(**{"distance_y": 0.1, "distance_z": 0.0, "max_speed": 0.1,
                                                   **request}))
            reason = getattr(r, "reason", None)
            # refused for the value: the reason names the field (not the mode, not a running move)
            checks.append((name, r is not None and not r.accepted and field_name in str(reason), reason))

        r = probe.call("set_mode", SetMode.Request(request=99))
        checks.append(("set_mode request=99", r is not None and not r.success, getattr(r, "reason", None)))
        for speed in (float("nan"), -0.1, 0.0):
            move_check(f"move max_speed={speed}", "max_speed", max_speed=speed)
        move_check("move distance_y=inf", "distance_y", distance_y=float("inf"))
        move_check("move distance_y=5 m", "distance_y", distance_y=5.0)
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
        for name, value in (("sample_loss_fraction", 1.5), ("late_command_fraction", -0.1),
                            ("command_watchdog_periods", 0)):
            r = probe.set_sim_parameter(name, value)
            checks.append((f"sim {name}={value}", r is not None and not r[0], r[1] if r else None))
        still = probe.mode() == MODE_LEVITATE
        alive = not run.dead()
        ok = all(refused and reason for _, refused, reason in checks) and alive and still
        answers = [{"request": n, "refused": bool(rf), "reason": rs} for n, rf, rs in checks]
        bad = [a["request"] for a in answers if not (a["refused"] and a["reason"])]
        res["answers"] = answers
        res["observed"] = (f"{sum(1 for a in answers if a['refused'] and a['reason'])} of {len(answers)} "
                           f"refused with a reason" + (f"; NOT refused/explained: {bad}" if bad else "")
                           + ("; still levitating" if still else f"; mode {probe.mode()}, not LEVITATE")
                           + ("; graph still running" if alive else f"; nodes died: {run.dead()}")
                           + "; " + "; ".join(f"{a['request']}: {str(a['reason'])[:90]!r}" for a in answers))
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


#: s (wall) the rig host is frozen in board_link_loss: the board counts it on its own clock
LINK_FREEZE = 1.0
#: board periods followed after the freeze before the controller's verdict is read
LINK_FOLLOW_PERIODS = 1500


def case_board_link_loss(workdir: Path) -> dict:
    """Board emulator + the shipped rig host (``sim_rig --board emulator``'s composition, in
    real time): the process hosting the driver, the estimator and the controller is frozen
    (SIGSTOP) for :data:`LINK_FREEZE` s, so no command reaches the board. Judged on the
    board's own sample count (its clock) and the nodes' reports, not on wall sleeps: the
    board's command watchdog, the driver's link-loss and stale-sample supervision on resume,
    the controller's verdict (FAULT with the safe output's reason: a ball on its support is
    never LEVITATE), then the explicit re-enable and a new lift-off."""
    res = {"name": "board_link_loss",
           "expected": "the rig host frozen 1 s: the board's command watchdog trips (command_timeout "
                       "50 ms) to the safe output (coil 0 V, FLAG_LINK_LOSS): the ball drops onto the "
                       "support, never onto the pole face; on resume the driver drops the stale backlog "
                       "and reports the link loss and the board time-out; the controller goes to FAULT "
                       "saying the rig is at its safe output (never LEVITATE with the ball on the support); "
                       "driver/reenable, reset and levitate lift the ball off again"}
    ns = unique_ns("link")
    from maglev_bringup import graph as G

    port, driver_port = G.free_udp_ports(2)
    cfg_dir = workdir / f"{ns}-config"
    shutil.copytree(G.repo_root() / "config", cfg_dir)
    from .graphrun import shipped

    cfg = shipped("realtime", "emulator")
    # real time on a shared 2-core machine: the graph at SCHED_FIFO (docs/performance.md),
    # each process taking it once built, as the graph ships (a promotion from outside
    # after a fixed wait caught a loaded machine's processes still designing: their BLAS
    # threads, spinning at FIFO 50 on both cores, held the designing threads for minutes)
    specs = G.sim_graph("realtime", "emulator", root=G.repo_root(), config_dir=cfg_dir,
                        board_port=port, driver_port=driver_port, compose=cfg.compose,
                        executor=cfg.executor, rt_priority=cfg.rt_priority)
    graph = G.Graph(specs, namespace=ns, env=dds_env(), log_dir=workdir / f"{ns}-logs", root=G.repo_root())
    probe = None
    try:
        graph.start()
        # the probe (a Python callback per sample) below the graph: at its priority it
        # took a core from the control path during lift-off (an estimate gap of 189 ms)
        from .graphrun import probe_priority

        probe = RigClient(ns, use_sim_time=False, truth=False, estimates=False,
                          rt_priority=probe_priority(50))
        from maglev_msgs.msg import RawSample
        from maglev_ros.qos import CONTROL

        flags: list[tuple[int, int, bool]] = []
        probe.node.create_subscription(RawSample, "raw_sample",
                                       lambda m: flags.append((m.seq, m.flags, m.enabled)), CONTROL)
        err = levitate(probe, timeout=60.0, settle_wall=1.0)
        levitated = err is None
        # the rig host (its process holds the driver: the driver's receive runs the loop),
        # or the driver's own process in a separate composition
        driver = next(c for c in graph.children
                      if c.name in ("rig", "driver") or "driver" in c.spec.args)
        seq_fault = flags[-1][0] if flags else 0
        modes_before = len(probe.modes)
        driver.signal_group(signal.SIGSTOP)
        time.sleep(LINK_FREEZE)
        driver.signal_group(signal.SIGCONT)
        # follow the board's clock: LINK_FOLLOW_PERIODS of its samples after the freeze (the
        # wall time that takes is the machine's business), or the controller's FAULT and
        # then as many periods
        n_freeze = int(round(LINK_FREEZE / 1e-3))
        probe.wait_for(lambda: bool(flags) and flags[-1][0] >= seq_fault + n_freeze + LINK_FOLLOW_PERIODS,
                       60.0)
        at_fault = list(flags)
        mode_fault = probe.mode()
        status = probe.last_status
        reasons = list(status.faults) if status is not None else []
        link = [f for f in at_fault if f[1] & FLAG_LINK_LOSS and f[0] > seq_fault]
        pole = [f for f in at_fault if f[1] & FLAG_POLE_CONTACT and f[0] > seq_fault]
        pole_before = [f for f in at_fault if f[1] & FLAG_POLE_CONTACT and f[0] <= seq_fault]
        support_end = bool(at_fault and at_fault[-1][1] & FLAG_ON_SUPPORT)
        powered_end = bool(at_fault and at_fault[-1][2])
        probe.wait_for(lambda: any("board link" in n and "time-out" in m
                                   for n, (_l, m) in probe.diag_messages.items()), 5.0)
        diag = _diagnostic_text(probe)
        drv = probe.diag("board link")
        stale = int(drv.get("samples_stale", "0") or 0)
        losses = int(drv.get("link_losses", "0") or 0)
        trips = int(drv.get("board_trips", "0") or 0)
        modes = [MODE_NAMES.get(m, str(m)) for _, m in probe.modes[modes_before:]]
        # the explicit re-enable, then reset and a new lift-off
        reenable = probe.trigger("driver_reenable")
        seq_reenable = flags[-1][0] if flags else 0
        probe.wait_for(lambda: bool(flags) and flags[-1][0] > seq_reenable
                       and not flags[-1][1] & FLAG_LINK_LOSS, 10.0)
        cleared = bool(flags) and flags[-1][0] > seq_reenable and not flags[-1][1] & FLAG_LINK_LOSS
        r = probe.set_mode("reset")
        reset_ok = bool(r is not None and r.success)
        err2 = levitate(probe, timeout=60.0, settle_wall=0.5) if cleared and reset_ok else "not tried"
        relifted = err2 is None
        pole += [f for f in flags[len(at_fault):] if f[1] & FLAG_POLE_CONTACT]
        safe_reason = any("safe output" in f for f in reasons)
        checks = {
            "levitated_before": levitated,
            "pole_never_touched": not pole,
            "board_watchdog_tripped": bool(link) and trips >= 1,
            "ball_on_support_power_off": support_end and not powered_end,
            "stale_backlog_dropped_link_loss_reported": stale > 0 and losses >= 1,
            "controller_fault_with_reason": mode_fault == MODE_FAULT and safe_reason,
            "reenabled_and_levitating_again": cleared and reset_ok and relifted,
        }
        res.update(levitated_before=levitated, levitate_error=err, link_loss_flags=len(link),
                   pole_contact_samples=len(pole), pole_contact_samples_before_fault=len(pole_before),
                   ball_on_support_at_end=support_end, power_stage_on_at_end=powered_end,
                   final_mode=MODE_NAMES.get(mode_fault, mode_fault), modes_after_fault=modes,
                   controller_faults=reasons[-3:], driver={"samples_stale": stale, "link_losses": losses,
                                                           "board_trips": trips},
                   reenable=reenable, reset_accepted=reset_ok, relift_error=err2,
                   diagnostic=diag[:600], checks=checks)
        res["observed"] = (
            f"{'levitating' if levitated else 'not levitating (' + str(err) + ')'} before; rig host frozen "
            f"{LINK_FREEZE:g} s: {len(link)} samples with FLAG_LINK_LOSS (board trips {trips}), pole contact "
            f"in {len(pole)} samples, {LINK_FOLLOW_PERIODS} board periods after the freeze: ball on the "
            f"support {support_end}, power stage {'on' if powered_end else 'off'}; driver: {stale} stale "
            f"samples dropped, {losses} link losses; controller {' > '.join(modes) or 'unchanged'}, final "
            f"{MODE_NAMES.get(mode_fault, mode_fault)}: {'; '.join(reasons[-2:]) or 'no reason'}; "
            f"re-enable {reenable}: FLAG_LINK_LOSS {'cleared' if cleared else 'NOT cleared'}, reset "
            f"{'accepted' if reset_ok else 'refused'}, lift-off again "
            f"{'LEVITATE' if relifted else 'failed (' + str(err2) + ')'}; "
            + "; ".join(f"{k}: {'yes' if v else 'NO'}" for k, v in checks.items()))
        res["passed"] = all(checks.values())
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
