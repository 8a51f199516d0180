"""``./maglev demo``: the simulated rig end to end through the ROS graph.

Starts the graph of ``sim_rig`` (:mod:`maglev_bringup.graph`: ``sim``,
``estimator``, ``controller`` as separate processes, ``recorder`` too unless
``--no-record``), then a client node (:class:`maglev_bringup.graph.RigClient`)
drives it through the services:

1. ``controller/set_mode`` LEVITATE: lift-off from the support, levitate;
2. the thesis impulses (SPEC section 7; the ``thesis_impulses`` scenario's
   forces when it exists, else 0.10/0.15/0.20 N for 10 ms) 1.0 s and 4.5 s
   after the ball settled, via ``sim/inject_disturbance``;
3. ``controller/move``: 250 mm at 225 mm/s (SPEC section 8), when the
   controller offers the service; wait for the settle window;
4. ``controller/set_mode`` LAND.

The summary (max |x|, lift-off settling time, horizontal ring-down time,
residual swing, final error, estimation error) is computed from the
``ground_truth`` the client recorded, with the same functions as
``./maglev simulate`` (:func:`maglev_analysis.metrics.run_summary`). The
exit status is 0 only when the run met the targets: |x| <= 1 mm, pole face
never touched, swing down to 10 % within 2 s after each impulse, residual
swing <= 0.1 mm, final error <= 0.1 mm (1 when not, 2 on bad arguments, 3
when the graph could not be brought up or a step failed). ``--plant`` /
``--perturb`` give the simulated rig (the sim node, or the board
emulator) its own plant (:mod:`maglev_bringup.truth_plant`); the summary then
has ``truth_plant``.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time
from pathlib import Path

HELP = "simulate the rig through the ROS graph: lift off, impulses, 250 mm move, land; check targets"

TARGETS = {
    "max_abs_x_m": 1.0e-3,
    "ring_down_time_s": 2.0,
    "residual_swing_m": 0.1e-3,
    "final_position_error_m": 0.1e-3,
}
#: s (wall), lockstep: the emulated board's longest wait for an answer (board.yaml's 0.5 s
#: trips the board's command watchdog when the machine is slow)
LOCKSTEP_WAIT = 5.0
#: sim parameters of the demo: ground truth at 100 Hz, enough for every metric (at 1 kHz the
#: client's Python executor falls behind a fast lockstep graph, and in real time its load
#: delays the loop)
DEMO_SIM = {"truth_decimation": 10}
DEFAULT_IMPULSES = ((1.0, (0.10, 0.15, 0.20), 0.01), (4.5, (0.10, 0.15, 0.20), 0.01))
#: s of sim time: how far past the rig's present an impulse is scheduled at first, then on
#: each retry after the sim refused one that the rig had passed before the request arrived
SCHEDULE_MARGINS = (0.1, 0.5, 2.0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                        help="lockstep (default: deterministic, sim time) or realtime")
    parser.add_argument("--board", choices=("sim", "emulator"), default="sim",
                        help="sim: the sim node's topics; emulator: board emulator + driver (UDP)")
    parser.add_argument("--bag", default=None, metavar="DIR", help="record the run into this bag directory")
    parser.add_argument("--no-record", action="store_true", help="do not start the recorder")
    parser.add_argument("--ns", default="", metavar="NS", help="namespace of the rig")
    parser.add_argument("--no-move", action="store_true", help="skip the conveyance move")
    parser.add_argument("--distance", type=float, default=0.25, metavar="M", help="move distance (m)")
    parser.add_argument("--speed", type=float, default=0.225, metavar="V", help="move speed (m/s)")
    parser.add_argument("--timeout", type=float, default=900.0, metavar="S",
                        help="wall-clock limit of the whole run (s)")
    parser.add_argument("--log-dir", default=None, metavar="DIR", help="node logs (default log/demo/...)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    from maglev_bringup import truth_plant
    from maglev_bringup.sim_rig import add_performance_arguments

    truth_plant.add_arguments(parser)

    add_performance_arguments(parser)


def _thesis_impulses():
    """(t relative to the start of the impulse phase, force, duration) of the scenario file."""
    try:
        from maglev_bringup import offline

        sc = offline.load_scenario("thesis_impulses")
    except Exception:  # noqa: BLE001 - no scenario file (yet): the SPEC's numbers
        return DEFAULT_IMPULSES
    imp = [(e.t, tuple(e.args.get("force", (0, 0, 0))), float(e.args.get("duration", 0.01)))
           for e in sc.events if e.action == "force" and e.args.get("kind", "impulse") == "impulse"]
    return tuple(imp) or DEFAULT_IMPULSES


_PROGRESS = sys.stdout


def say(text: str) -> None:
    """A progress line (on stderr with --json, so that stdout is the JSON alone)."""
    print(text, file=_PROGRESS, flush=True)


class _Terminated(Exception):
    pass


def _on_term(signum, _frame):
    raise _Terminated(signal.Signals(signum).name)


def run(args: argparse.Namespace) -> int:
    from maglev_bringup.graph import Graph, GraphError, RigClient, find_executable, repo_root, sim_graph
    from maglev_bringup.sim_rig import default_log_dir

    global _PROGRESS
    _PROGRESS = sys.stderr if args.json else sys.stdout
    root = repo_root()
    record = not args.no_record
    if record:
        try:
            find_executable("maglev_analysis", "recorder", root)
        except GraphError:
            record = False
            print("demo: recorder not installed: no bag", file=sys.stderr)
    bag = args.bag
    if record and not bag:
        bag = str(root / "bags" / time.strftime("demo_%Y%m%d_%H%M%S"))
    from maglev_bringup.graph import free_udp_ports

    ports = free_udp_ports(2) if args.board == "emulator" else (None, None)
    from maglev_bringup.sim_rig import compose_for, rt_priority_for

    from maglev_model.validation import ParameterError

    log_dir = Path(args.log_dir) if args.log_dir else default_log_dir(root, "demo", args.ns)
    tap = None
    try:
        truth, plant_file = _truth_plant(args, log_dir)
        priority, note = rt_priority_for(args.mode, args.rt_priority)
        if note:
            print(f"demo: {note}", file=sys.stderr)
        compose = compose_for(args.compose, args.mode, record, args.board)
        board_args = []
        if args.board == "emulator":     # the board's own process; its truth through a shared file
            tap = BoardTruth.create()
            board_args = ["--truth", str(tap.store.path)]
            if args.mode == "lockstep":
                board_args += ["--lockstep-wait", str(LOCKSTEP_WAIT)]
            if plant_file:
                board_args += ["--plant-file", plant_file]
        specs = sim_graph(args.mode, args.board, record=record, bag_dir=bag, root=root,
                          board_port=ports[0], driver_port=ports[1], compose=compose,
                          executor=args.executor, rt_priority=priority, board_args=board_args,
                          sim_parameters={**DEMO_SIM, **({"plant_file": plant_file} if plant_file else {})})
        graph = Graph(specs, namespace=args.ns, root=root, log_dir=log_dir)
    except (ParameterError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        if tap is not None:
            tap.close()
        return 2
    old_term = signal.signal(signal.SIGTERM, _on_term)
    client = None
    try:
        try:
            graph.start()
        except GraphError as exc:
            print(f"demo: error: {exc}", file=sys.stderr)
            return 3
        say(f"demo: graph up ({', '.join(f'{c.name} ({c.pid})' for c in graph.children)}), "
            f"{args.mode}, logs in {graph.log_dir}")
        realtime = args.mode == "realtime"
        # with the emulated board the estimates' stamps are the only link between the
        # controller's stamps (move_progress, status) and the board's time (no ground_truth)
        client = RigClient(args.ns, use_sim_time=not realtime and tap is None,
                           estimates=not realtime or tap is not None)
        summary = drive(client, graph, args, bag if record else None, truth=tap)
        if truth is not None:
            summary["truth_plant"] = truth.as_dict()
    except _Terminated as exc:
        print(f"demo: stopped by {exc}", file=sys.stderr)
        return 130
    except DemoError as exc:
        print(f"demo: error: {exc}", file=sys.stderr)
        for stamp, mode_name, faults in (client.fault_log if client is not None else [])[-8:]:
            print(f"demo:   t = {stamp:.3f} s  controller {mode_name}"
                  + (f": {'; '.join(faults)}" if faults else ""), file=sys.stderr)
        for child in graph.check():
            print(graph.describe_exit(child), file=sys.stderr)
        return 3
    finally:
        if client is not None:
            client.close()
        graph.stop()
        if tap is not None:
            tap.close()
        signal.signal(signal.SIGTERM, old_term)
    if args.json:
        from maglev_bringup.offline import to_jsonable

        print(json.dumps(to_jsonable(summary), allow_nan=False))
    else:
        print_summary(summary)
    return 0 if summary["passed"] else 1


class DemoError(RuntimeError):
    pass


def _truth_plant(args, log_dir: Path) -> tuple:
    """``(TruthPlant or None, plant file of the simulated rig or "")`` of ``--plant``/``--perturb``:
    a perturbed plant is written to ``truth_plant.yaml`` in the run's log directory."""
    from maglev_bringup import truth_plant

    truth = truth_plant.from_arguments(args)
    return truth, (truth.file_for(log_dir) if truth is not None else "")


def _check_graph(graph) -> None:
    dead = graph.check()
    if dead:
        raise DemoError("; ".join(graph.describe_exit(c, tail=10) for c in dead))


class BoardTruth:
    """The demo's side of the board emulator's ground truth (:mod:`maglev_sim.truth_tap`).

    With ``--board emulator`` the UDP board has no way to report the true state or to
    take a disturbance. The emulator, a process of its own, writes every tick's truth
    into a shared file and takes disturbance requests from it between ticks; this
    reads the file. It offers the client's truth API (``truth_rows``, ``sim_time``,
    ``truth_count``, ``latest_seq``, ``inject``).
    """

    #: rows the file holds: 20 minutes of board time at 1 kHz (the demo's sequence is
    #: under a minute; the board ticks from its start, before the client connects)
    CAPACITY = 1_200_000

    def __init__(self, store):
        self.store = store

    @classmethod
    def create(cls) -> "BoardTruth":
        from maglev_sim.truth_tap import TruthStore

        return cls(TruthStore.create(cls.CAPACITY))

    def _full(self) -> None:
        if self.store.full():
            raise DemoError(f"the board emulator's truth file is full ({self.store.capacity} rows): "
                            f"the board ran longer than the demo allows")

    def truth_rows(self):
        self._full()
        return self.store.copy()

    def sim_time(self) -> float:
        self._full()
        last = self.store.last()
        return 0.0 if last is None else float(last[0])

    def truth_count(self) -> int:
        return self.store.count()

    def latest_seq(self) -> int:
        last = self.store.last()
        return 0 if last is None else int(last[1])

    def inject(self, force, start_time, duration, kind="impulse"):
        from types import SimpleNamespace

        from maglev_model.validation import check_choice
        from maglev_sim.engine import FORCE_KINDS

        kind = check_choice("kind", kind, FORCE_KINDS)
        accepted, reason = self.store.post(FORCE_KINDS.index(kind), force, start_time, duration)
        return SimpleNamespace(accepted=accepted, reason=reason)

    def close(self) -> None:
        self.store.close(remove=True)


class Session:
    """One scripted run against a live graph through a :class:`RigClient`.

    The steps of the demo (:meth:`levitate`, :meth:`impulses`, :meth:`move`,
    :meth:`land`) wait on *sim* time (the ground truth's stamps) with a
    wall-clock budget ``timeout`` for the whole session; :meth:`summary`
    computes the metrics. The graph tests use it too.
    """

    def __init__(self, client, graph=None, timeout: float = 300.0, truth=None):
        self.client = client
        self.truth = truth  # None: the client's ground_truth subscription; else a BoardTruth
        self.graph = graph
        self.timeout = timeout
        self.deadline = time.monotonic() + timeout
        self.requests: list = []
        self.events: list = []
        self.moves: list = []
        self.wall0 = time.monotonic()
        self.seq0 = 0
        self.counters0: dict | None = None

    def sim_time(self) -> float:
        """Sim time recorded so far (the ground truth in hand)."""
        return self.client.sim_time() if self.truth is None else self.truth.sim_time()

    def now(self) -> float:
        """The rig's present sim time (ahead of :meth:`sim_time` when the recording lags):
        the time base of requests and scheduled disturbances."""
        return self.client.now() if self.truth is None else self.truth.sim_time()

    def truth_rows(self):
        return self.client.truth() if self.truth is None else self.truth.truth_rows()

    def left(self) -> float:
        remaining = self.deadline - time.monotonic()
        if remaining <= 0:
            raise DemoError(f"the run took longer than the {self.timeout:g} s wall-clock budget "
                            f"(sim time {self.sim_time():.3f} s)")
        if self.graph is not None:
            _check_graph(self.graph)
        return remaining

    def wait_sim(self, t_sim: float) -> None:
        while self.sim_time() < t_sim - 1e-9:
            self.client.wait_for(lambda: self.sim_time() >= t_sim - 1e-9, min(1.0, self.left()))

    def connect(self, services=("set_mode", "inject_disturbance")) -> None:
        """Wait for the services and the first sample."""
        c = self.client
        missing = c.wait_for_services(list(services), min(60.0, self.left()))
        if missing:
            raise DemoError(f"services not available: {', '.join(missing)}")
        src = c if self.truth is None else self.truth
        if not c.wait_for(lambda: src.truth_count() > 0, min(60.0, self.left())):
            raise DemoError("no ground_truth received")
        if not c.wait_for(lambda: c.mode() is not None, min(60.0, self.left())):
            raise DemoError("no controller_status received")
        self.wall0 = time.monotonic()
        self.seq0 = src.latest_seq()
        if self.truth is None:  # the sim's counters (realtime: deadline statistics)
            c.wait_for(lambda: c.sim_counters() is not None, min(3.0, self.left()))
            if not c.use_sim_time:
                self._reset_statistics()
        self.counters0 = c.sim_counters()

    def _reset_statistics(self) -> None:
        """Real time: the sim's latency histograms from now on (not the graph's start-up:
        discovery, the first calls), and its counters from a status made after the reset."""
        from maglev_bringup.graph import statistics_reset_seq
        from std_srvs.srv import Trigger

        c = self.client
        r = c.call("reset_statistics", Trigger.Request(), min(10.0, self.left()))
        seq = statistics_reset_seq(None if r is None else (r.success, r.message))
        if seq is None:
            raise DemoError("sim/reset_statistics did not answer: no deadline statistics")
        if not c.wait_for(lambda: (c.sim_counters() or {}).get("seq", -1) > seq,
                          min(5.0, self.left())):
            raise DemoError(f"no simulator status after the statistics reset at seq {seq}")

    def levitate(self, settle: float = 1.0, limit: float = 20.0) -> float:
        """Request LEVITATE, wait for it, then ``settle`` s; returns the sim time then."""
        from maglev_bringup.offline import MODE_LEVITATE

        c = self.client
        t_req = self.now()
        r = c.set_mode("levitate")
        if r is None or not r.success:
            raise DemoError(f"levitate refused: {getattr(r, 'reason', 'no answer')}")
        self.requests.append((t_req, "levitate", True, ""))
        while not c.wait_for_mode(MODE_LEVITATE, min(1.0, self.left())):
            if self.now() > t_req + limit:
                st = c.last_status
                why = "; ".join(getattr(st, "faults", []) or []) if st is not None else ""
                raise DemoError(f"no LEVITATE {limit:g} s after the request (mode {c.mode()}"
                                + (f": {why}" if why else "") + ")")
        t_lev = max(self.now(), t_req)
        self.wait_sim(t_lev + settle)
        return t_lev + settle

    def impulses(self, t0: float, impulses=None, after: float = 3.5) -> float:
        """Schedule the impulses at ``t0 + rel`` (sim time) and wait ``after`` s past the last.

        Each goes to the sim ahead of time. When the rig has passed an impulse's time before
        its request arrived (a starved client: the sim refuses it, naming ``start_time``), it
        and the later ones are moved past the present read anew, by the margins of
        :data:`SCHEDULE_MARGINS` in turn, keeping their spacing; the events record the
        times the sim accepted."""
        impulses = _thesis_impulses() if impulses is None else impulses
        inject = (self.client if self.truth is None else self.truth).inject
        shift = max(0.0, self.now() + SCHEDULE_MARGINS[0] - t0)   # never in the rig's past
        for rel, force, dur in impulses:
            for margin in SCHEDULE_MARGINS[1:] + (None,):
                resp = inject(force, t0 + shift + rel, dur)
                if resp is not None and resp.accepted:
                    break
                reason = getattr(resp, "reason", "no answer")
                if margin is None or not reason.startswith("start_time"):
                    raise DemoError(f"inject_disturbance refused: {reason}")
                shift = max(shift, self.now() + margin - t0 - rel)
            self.events.append(("force", t0 + shift + rel, {"kind": "impulse", "force": list(force),
                                                            "duration": dur}))
        end = t0 + shift + max([rel for rel, _, _ in impulses] + [0.0]) + after
        self.wait_sim(end)
        return end

    def move(self, distance: float, speed: float, settle: float = 3.0) -> dict | None:
        """``controller/move`` along y; waits until ``settle`` s after the planned end.
        None when the controller offers no move service."""
        c = self.client
        if c.wait_for_services(["move"], min(2.0, self.left())):
            return None
        truth = self.truth_rows()
        start = [float(truth[-1, 2 + 7]), float(truth[-1, 2 + 9])] if truth.size else [0.0, 0.0]
        t_move = self.now()
        resp = c.move(distance, 0.0, speed)
        if resp is None or not resp.accepted:
            raise DemoError(f"move refused: {getattr(resp, 'reason', 'no answer')}")
        mv = {"t": t_move, "accepted": True, "reason": "", "distance": [distance, 0.0],
              "max_speed": speed, "start_slider": start, "move_id": int(resp.move_id),
              "duration": float(resp.duration), "planned_end": t_move + float(resp.duration)}
        self.moves.append(mv)
        self.events.append(("move", t_move, {"distance_y": distance, "max_speed": speed}))
        self.wait_sim(mv["planned_end"] + settle)
        # the controller's own clock of the move: the first progress report's stamp plus
        # its time left (the service call above can return a sample after the start);
        # `./maglev analyze` reads the same from the bag, so both agree exactly
        reports = [(t, m) for t, m in c.progress_reports() if int(m.move_id) == mv["move_id"]]
        if reports:
            running = [(t, m) for t, m in reports if int(m.state) == 0] or reports  # STATE_RUNNING
            mv["t"] = float(reports[0][0])
            mv["planned_end"] = float(running[0][0] + running[0][1].time_left)
        p = c.last_progress
        if p is not None:
            mv["end_progress"] = {"state": int(p.state), "message": p.message,
                                  "residual_swing": list(p.residual_swing)}
        return mv

    def land(self, limit: float = 10.0) -> bool:
        from maglev_bringup.offline import MODE_IDLE

        c = self.client
        t_land = self.now()
        r = c.set_mode("land")
        ok = bool(r is not None and r.success)
        self.requests.append((t_land, "land", ok, getattr(r, "reason", "no answer")))
        landed = False
        while ok:
            if c.wait_for_mode(MODE_IDLE, min(1.0, self.left())):
                landed = True
                break
            if self.now() > t_land + limit:
                break
        self.wait_sim(self.now() + 0.2)
        return landed

    def summary(self) -> dict:
        wall = time.monotonic() - self.wall0
        src = self.client if self.truth is None else self.truth
        steps = src.latest_seq() - self.seq0
        return summarise(self.truth_rows(), self.client, self.requests, self.events, self.moves,
                         steps, wall)


def drive(client, graph, args, bag: str | None, truth=None) -> dict:
    """The demo sequence; returns the summary dict (see :func:`summarise`)."""
    ses = Session(client, graph, args.timeout, truth)
    ses.connect(["set_mode"] + (["inject_disturbance"] if truth is None else []))
    t0 = ses.levitate()
    say(f"demo: levitating, settled at t = {t0:.3f} s")
    ses.impulses(t0)
    say(f"demo: impulses done at t = {ses.sim_time():.3f} s")
    if not args.no_move:
        mv = ses.move(args.distance, args.speed)
        if mv is None:
            say("demo: controller/move not offered: no move")
        else:
            say(f"demo: move {mv['move_id']} done ({mv['duration']:.3f} s planned)")
    landed = ses.land()
    st = client.last_status
    why = "" if landed or st is None else (f" (controller {st.mode_name}"
                                           + (f": {'; '.join(st.faults)}" if st.faults else "") + ")")
    say(f"demo: {'landed' if landed else 'landing not confirmed'} at t = {ses.sim_time():.3f} s{why}")
    summary = ses.summary()
    summary["landed"] = landed
    summary["deadlines"] = deadline_statistics(ses.counters0, client.sim_counters())
    log = list(client.fault_log)
    stamps = [stamp for stamp, _, _ in log]
    times = stamps if client.use_sim_time or not log else client.sample_times(stamps).tolist()
    summary["controller_modes"] = [{"t": t, "mode": mode, "faults": list(faults)}
                                   for t, (_, mode, faults) in zip(times, log)]
    summary["mode"] = args.mode
    summary["bag"] = bag
    return summary


def deadline_statistics(start: dict | None, end: dict | None) -> dict | None:
    """The simulator's deadline counters over the run (from ``start``, the counters when
    the session connected, to ``end``): a command is on time when it reached the sim
    before the next sample tick; a missing one was held over (the board's behaviour)."""
    if end is None:
        return None
    from maglev_bringup.graph import SIM_COUNTERS, on_time_fraction

    start = start or {k: 0 for k in end}
    d = {k: end[k] - start.get(k, 0) for k in SIM_COUNTERS}
    ticks = max(d["seq"], 1)
    out = {"ticks": d["seq"], "missing_commands": d["missing_commands"],
           "late_commands": d["late_commands"], "overruns": d["overruns"],
           "on_time_fraction": 1.0 - d["missing_commands"] / ticks}
    # real time: the sim's own latency histogram (scheduled tick -> command arrival), reset
    # when the session connected (Session.connect); the counts as differences, like the ticks
    # (from the sim's start they counted the ticks before the controller was up as late)
    for k in ("latency_p50_us", "latency_p99_us", "latency_max_us"):
        if k in end:
            out[k] = end[k]
    if "late_answers" in end:
        out["late_answers"] = end["late_answers"] - start.get("late_answers", 0.0)
    if end.get("latency_samples"):
        out["on_time_fraction"] = on_time_fraction(start, end)
    return out


def summarise(gt, client, requests, events, moves, steps: int, wall: float) -> dict:
    """Metrics from the recorded ground truth ``gt`` (RigClient rows; offline's
    definitions) and the target check."""
    import numpy as np

    from maglev_bringup.offline import Event, OfflineResult, compute_metrics

    source = "ground_truth"
    if gt.shape[0] == 0:
        raise DemoError("no ground truth recorded (board emulator without ground_truth?)")
    t, seq = gt[:, 0], gt[:, 1].astype(np.int64)
    truth = gt[:, 2:13]
    est_rows = client.estimates() if hasattr(client, "estimates") else np.zeros((0, 11))
    est = np.full((t.size, 9), np.nan)
    if est_rows.shape[0]:
        order = np.argsort(est_rows[:, 1])
        eseq = est_rows[order, 1].astype(np.int64)
        idx = np.searchsorted(eseq, seq)
        ok = (idx < eseq.size) & (eseq[np.minimum(idx, eseq.size - 1)] == seq)
        est[ok] = est_rows[order][idx[ok], 2:11]
    status = client.status_history()
    mode = np.zeros(t.size, dtype=np.int8)
    if status.shape[0]:
        order = np.argsort(status[:, 1], kind="stable")
        sseq = status[order, 1]
        smode = status[order, 2]
        idx = np.searchsorted(sseq, seq, side="right") - 1
        mode = np.where(idx >= 0, smode[np.maximum(idx, 0)], 0).astype(np.int8)
    flags = (gt[:, 16] > 0.5).astype(np.uint32) * 2 + (gt[:, 17] > 0.5).astype(np.uint32) * 4
    evs = [Event(tt, a, d) for a, tt, d in events if a in ("force", "move")]
    evs += [Event(r[0], r[1], {}) for r in requests]
    evs.sort(key=lambda e: e.t)
    res = OfflineResult(
        scenario="demo", dt=float(np.median(np.diff(t))) if t.size > 1 else 0.0, t=t, truth=truth,
        estimate=est, command=np.zeros((t.size, 3)), enable=np.ones(t.size, bool),
        mode=mode, current=truth[:, 6], flags=flags, force=gt[:, 13:16], events=evs, moves=moves,
        requests=list(requests),
        steps=int(steps), wall_time=float(wall))
    m = compute_metrics(res)  # rms_estimation_error_m: over the samples that have an estimate
    checks = check_targets(m, with_move=bool(moves))
    return {"metrics": m, "checks": checks, "passed": all(c["ok"] for c in checks),
            "source": source, "samples": int(t.size), "steps": int(steps), "wall_time_s": wall,
            "steps_per_second": steps / wall if wall > 0 else None, "moves": moves}


def check_targets(m: dict, with_move: bool) -> list[dict]:
    def val(v):
        return math.nan if v is None else float(v)

    out = [
        {"name": "max |x| <= 1 mm", "value": m.get("max_abs_x_m"),
         "ok": val(m.get("max_abs_x_m")) <= TARGETS["max_abs_x_m"]},
        {"name": "pole face never touched", "value": m.get("touched_pole_face"),
         "ok": m.get("touched_pole_face") is False},
    ]
    rd = m.get("ring_down_time_s") or {}
    for axis in ("y", "z"):
        v = rd.get(axis)
        out.append({"name": f"{axis} swing to 10 % within 2 s", "value": v,
                    "ok": v is not None and val(v) <= TARGETS["ring_down_time_s"]})
    rs = m.get("residual_swing_m") or {}
    for axis in ("y", "z"):
        v = rs.get(axis)
        out.append({"name": f"residual {axis} swing <= 0.1 mm"
                    + (" (after the move)" if with_move else " (after the impulses)"),
                    "value": v, "ok": val(v) <= TARGETS["residual_swing_m"]})
    fe = m.get("final_position_error_m")
    out.append({"name": "final error <= 0.1 mm" + (" (slider travel)" if with_move else " (x)"),
                "value": fe, "ok": val(fe) <= TARGETS["final_position_error_m"]})
    return out


def _mm(v) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v * 1e3:.3f} mm"


def _s(v) -> str:
    return "still ringing" if v is None or not math.isfinite(v) else f"{v:.3f} s"


def print_summary(s: dict) -> None:
    m = s["metrics"]
    rd = m.get("ring_down_time_s") or {}
    rs = m.get("residual_swing_m") or {}
    est = m.get("rms_estimation_error_m") or {}
    sps = s.get("steps_per_second")
    print(f"demo summary ({s.get('mode')}, {s['samples']} ground-truth samples, "
          f"{s['steps']} steps in {s['wall_time_s']:.1f} s = {sps or 0:.0f} steps/s):")
    print(f"  max |x| while levitating   {_mm(m.get('max_abs_x_m'))}")
    print(f"  pole face touched          {'yes' if m.get('touched_pole_face') else 'no'}")
    print(f"  lift-off settling time     {_s(m.get('settling_time_s'))}"
          f" (|x - final| <= {_mm(m.get('settling_tolerance_m'))})")
    print(f"  ring-down to 10 %          y {_s(rd.get('y'))}, z {_s(rd.get('z'))}")
    print(f"  residual swing             y {_mm(rs.get('y'))}, z {_mm(rs.get('z'))}"
          f" (after the {m.get('residual_swing_after')})")
    print(f"  final error                {_mm(m.get('final_position_error_m'))}")
    print(f"  rms estimation error       x {_mm(est.get('x'))}, y {_mm(est.get('y'))}, z {_mm(est.get('z'))}")
    dl = s.get("deadlines")
    if dl:
        print(f"  deadlines (sim)            {100 * dl['on_time_fraction']:.2f} % of {dl['ticks']} "
              f"commands on time; {dl['missing_commands']} held over, {dl['late_commands']} late, "
              f"{dl['overruns']} sim overruns"
              + (f"; latency p50 {dl['latency_p50_us']:.0f} us, p99 {dl['latency_p99_us']:.0f} us, "
                 f"max {dl['latency_max_us']:.0f} us" if "latency_p99_us" in dl else ""))
    if s.get("bag"):
        print(f"  bag                        {s['bag']}")
    if s.get("truth_plant"):
        diffs = s["truth_plant"]["differences"]
        print("  truth plant (rig only)     " + (", ".join(f"{k} x{v['factor']:.4g}" for k, v in diffs.items())
                                               or "= design plant"))
    for c in s["checks"]:
        print(f"  [{'ok' if c['ok'] else 'FAIL'}] {c['name']}")
    print("demo: targets met" if s["passed"] else "demo: targets NOT met")
