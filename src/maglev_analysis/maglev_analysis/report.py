"""Thesis-style reports from rosbag2 bags (pure, no rclpy): metrics and figures.

``./maglev analyze BAG --json [--plots DIR]`` is :func:`analyze`:

1. :func:`load_run` reads whatever of the graph's topics the bag holds
   (any namespace; ``raw_sample``, ``ground_truth``, ``state_estimate``,
   ``actuator_command``, ``controller_status``, ``move_progress``,
   ``/diagnostics``) into numpy arrays, and reconstructs the run's events:
   mode requests from the controller's mode transitions (LIFTOFF = levitate
   request, LANDING = land request), impulses and steps from the ground
   truth's disturbance force, moves from ``move_progress`` (planned end =
   stamp + time left; distance = change of the conveyor's reference, the
   measured slider position plus the message's ``position_error``).
2. :func:`summary_metrics` computes the run's summary with
   :func:`maglev_analysis.metrics.run_summary` (the function the offline
   runner and the demo use too), from the ground truth, or from the state
   estimate on the real rig. :func:`extra_metrics` adds what only a bag has: deviations and
   tracking error, estimation error against the ground truth, deadline
   statistics from seq numbers and stamps (missing seqs, sample -> command
   latency), the recorder's drop counters.
3. :func:`plot_run` draws the figures in the manner of Figs 4.9-4.12 and
   5.9-5.36 (time histories of x, y, z, slider position/velocity, coil
   current and voltage, Hall voltages, tracking error, latency).

Missing topics only remove the metrics that need them (reported as null).
"""

from __future__ import annotations

import math
import os
from collections import namedtuple
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import bagcolumns, bagio, bagtools
from . import metrics as M

__all__ = ["Run", "analyze", "extra_metrics", "load_run", "plot_run", "summary_metrics", "to_jsonable"]

MODE_IDLE, MODE_LIFTOFF, MODE_LEVITATE, MODE_LANDING, MODE_ESTOP, MODE_FAULT = range(6)
MODE_NAMES = ("IDLE", "LIFTOFF", "LEVITATE", "LANDING", "ESTOP", "FAULT")
PROGRESS_RUNNING, PROGRESS_DONE, PROGRESS_CANCELLED, PROGRESS_ABORTED = range(4)
FLAG_POLE_CONTACT = 2
FLAG_ON_SUPPORT = 4

# 11-state indices
_X, _Y, _Z, _I, _YS, _YS_DOT, _ZS, _ZS_DOT = 0, 2, 4, 6, 7, 8, 9, 10

Event = namedtuple("Event", "t action args")

TOPICS = ("raw_sample", "ground_truth", "state_estimate", "actuator_command", "controller_status",
          "move_progress", "/diagnostics")


@dataclass
class Run:
    """One recorded run as arrays (see :func:`load_run`). Absent topics are None."""

    bag: str
    topics: dict[str, int]
    t: np.ndarray  #: (N,) s, the time axis of ``truth`` (or of the raw samples without truth)
    seq: np.ndarray  #: (N,) sample seq of each row
    source: str  #: "ground_truth" or "state_estimate": where the positions come from
    position: np.ndarray  #: (N, 11) true state, or the estimate mapped to the 11-state layout
    truth: np.ndarray | None = None  #: (N, 11)
    force: np.ndarray | None = None  #: (N, 3) N
    pole_contact: np.ndarray | None = None
    on_support: np.ndarray | None = None
    estimate: np.ndarray | None = None  #: (N, 9) matched by seq (nan where missing)
    mode: np.ndarray | None = None  #: (N,) forward-filled by seq
    raw: dict[str, np.ndarray] | None = None
    command: dict[str, np.ndarray] | None = None
    status: dict[str, np.ndarray] | None = None
    progress: dict[str, np.ndarray] | None = None
    recorder: dict[str, Any] | None = None
    events: list = field(default_factory=list)
    moves: list = field(default_factory=list)
    requests: list = field(default_factory=list)
    period: float = 1.0e-3


# ----------------------------------------------------------------------------
# loading


def _find(topics, base: str, namespace: str | None) -> str | None:
    if base.startswith("/"):
        return base if base in topics else None
    if namespace is not None:
        name = "/" + "/".join(p for p in (namespace.strip("/"), base) if p)
        return name if name in topics else None
    matches = sorted(t for t in topics if t == "/" + base or t.endswith("/" + base))
    return matches[0] if matches else None


#: The fields each topic's metrics need (decoded in bulk: :mod:`maglev_analysis.bagcolumns`)
_STAMP = bagcolumns.STAMP
FIELDS = {
    "raw_sample": ("seq", *_STAMP, "period", "current", "hall", "slider_position", "slider_velocity",
                   "coil_voltage", "slider_command", "enabled", "flags"),
    "ground_truth": ("seq", *_STAMP, "state", "disturbance_force", "pole_contact", "on_support"),
    "state_estimate": ("seq", *_STAMP, "state", "nis", "valid"),
    "actuator_command": ("seq", *_STAMP, "coil_voltage", "slider_velocity", "enable"),
    "controller_status": ("seq", *_STAMP, "mode", "move_active", "move_id", "tracking_error",
                          "slider_reference", "gap_reference", "late_estimates"),
    "move_progress": (*_STAMP, "move_id", "state", "fraction", "position_error", "residual_swing",
                      "time_left"),
    "/diagnostics": None,  # the serialized messages: only the recorder's last status is read
}



def _column(c, name: str, dtype) -> np.ndarray:
    """Field ``name`` of ``c`` as ``dtype``, taken out of ``c.fields``: the decoded array
    itself when it has that type already (most fields are float64), else a converted copy."""
    return c.fields.pop(name).astype(dtype, copy=False)


def _matrix(c, names) -> np.ndarray:
    """Columns side by side as one float64 array (``stamp`` and the named fields).

    Written into one preallocated array, each field taken out of ``c.fields``
    as it is copied: an hour's topic costs its float64 matrix and what is left
    of its decoded columns, not a float64 copy of every part besides.
    """
    n = len(c)
    widths = [1 if name == "stamp" else int(np.prod(c.fields[name].shape[1:])) for name in names]
    out = np.empty((n, sum(widths)), dtype=np.float64)
    j = 0
    for name, w in zip(names, widths):
        v = bagcolumns.stamps(c) if name == "stamp" else c.fields.pop(name)
        out[:, j:j + w] = v.reshape(n, w)
        j += w
    return out


def _recorder_status(datas: list, store) -> dict | None:
    """The recorder's counters from the last ``/diagnostics`` message that has its status
    (the messages are deserialized newest first, until one has it)."""
    for data in reversed(datas):
        msg = store.deserialize_cdr(data, "diagnostic_msgs/msg/DiagnosticArray")
        found = [st for st in msg.status if st.name.endswith("recorder")]
        if found:
            st = found[-1]
            recorder = {kv.key: kv.value for kv in st.values if not kv.key.startswith("topic ")}
            recorder["level"] = int(st.level)
            recorder["message"] = st.message
            return recorder
    return None


def load_run(path: os.PathLike | str, namespace: str | None = None,
             move_distance: float | None = None, reader: str = "mcap") -> Run:
    """Read a bag into a :class:`Run` (see the module docstring).

    ``namespace`` picks a rig when the bag holds several; ``move_distance``
    (m, along y) overrides the distance of the moves when the bag's
    ``controller_status`` cannot tell it. A bag directory with files cut
    short raises :class:`maglev_analysis.bagtools.BagNeedsRecovery` (a
    ``ValueError`` naming ``./maglev bag recover``).

    Only the topics and fields of :data:`FIELDS` are read, decoded a chunk at
    a time into numpy columns (:func:`maglev_analysis.bagcolumns.read_columns`);
    of ``/diagnostics`` only the last message with the recorder's status is
    deserialized. ``reader="rosbags"`` deserializes every message with rosbags
    instead (the reference the bulk decoding is tested against; ~33 us a message).
    """
    bag = str(path)
    if Path(bag).is_dir():
        bagtools.check_complete(bag)
    store = bagio.typestore()
    counts = bagio.topic_counts(bag)
    names = {b: _find(counts, b, namespace) for b in TOPICS}
    got = bagcolumns.read_columns(bag, {names[k]: f for k, f in FIELDS.items() if names[k]}, store,
                                  reader=reader)
    data: dict[str, Any] = {}

    # each topic's decoded columns are taken out of `got` as they are converted, so that
    # the float64 arrays of the run replace them rather than add to them
    if names["raw_sample"]:
        c = got.pop(names["raw_sample"])
        data["raw"] = {"seq": _column(c, "seq", np.int64), "stamp": bagcolumns.stamps(c), "recv": c.log_time * 1e-9,
                       "period": _column(c, "period", np.float64),
                       "current": _column(c, "current", np.float64),
                       "hall": _matrix(c, ["hall"]), "slider_position": _matrix(c, ["slider_position"]),
                       "slider_velocity": _matrix(c, ["slider_velocity"]),
                       "coil_voltage": _column(c, "coil_voltage", np.float64),
                       "slider_command": _matrix(c, ["slider_command"]),
                       "enabled": _column(c, "enabled", bool), "flags": _column(c, "flags", np.int64)}
    if names["ground_truth"]:
        data["truth"] = _matrix(got.pop(names["ground_truth"]),
                                ["seq", "stamp", "state", "disturbance_force", "pole_contact",
                                 "on_support"]).reshape(-1, 18)
    if names["state_estimate"]:
        data["est"] = _matrix(got.pop(names["state_estimate"]),
                              ["seq", "stamp", "state", "nis", "valid"]).reshape(-1, 13)
    if names["actuator_command"]:
        c = got.pop(names["actuator_command"])
        data["cmd"] = {"seq": _column(c, "seq", np.int64), "stamp": bagcolumns.stamps(c), "recv": c.log_time * 1e-9,
                       "coil_voltage": _column(c, "coil_voltage", np.float64),
                       "slider_velocity": _matrix(c, ["slider_velocity"]),
                       "enable": _column(c, "enable", bool)}
    if names["controller_status"]:
        c = got.pop(names["controller_status"])
        data["status"] = {"seq": _column(c, "seq", np.int64), "stamp": bagcolumns.stamps(c), "recv": c.log_time * 1e-9,
                          "mode": _column(c, "mode", np.int64),
                          "move_active": _column(c, "move_active", bool),
                          "move_id": _column(c, "move_id", np.int64),
                          "tracking_error": _matrix(c, ["tracking_error"]),
                          "slider_reference": _matrix(c, ["slider_reference"]),
                          "gap_reference": _column(c, "gap_reference", np.float64),
                          "late_estimates": _column(c, "late_estimates", np.float64)}
    if names["move_progress"]:
        c = got.pop(names["move_progress"])
        data["progress"] = {"stamp": bagcolumns.stamps(c), "recv": c.log_time * 1e-9,
                            "move_id": _column(c, "move_id", np.int64),
                            "state": _column(c, "state", np.int64),
                            "fraction": _column(c, "fraction", np.float64),
                            "position_error": _matrix(c, ["position_error"]),
                            "residual_swing": _matrix(c, ["residual_swing"]),
                            "time_left": _column(c, "time_left", np.float64)}
    bagcolumns.release_free_memory()  # the decoded columns' pages, now that the run's arrays replaced them
    recorder = None
    if names["/diagnostics"]:
        recorder = _recorder_status(got[names["/diagnostics"]].data or [], store)
    return _assemble(bag, counts, data, recorder, move_distance)


def _sim_time(stamps: np.ndarray) -> bool:
    """Stamps that are sim time (start near 0), not wall-clock epoch times."""
    return stamps.size > 0 and float(np.nanmin(stamps)) < 1.0e8


def _by_first_column(rows: np.ndarray) -> np.ndarray:
    """``rows`` stably sorted by their first column (the seq); the array itself, not a copy,
    when it is in order already (as a recorded run is: the stable sort is then the identity)."""
    key = rows[:, 0]
    if np.all(key[1:] >= key[:-1]):
        return rows
    return rows[np.argsort(key, kind="stable")]


def _assemble(bag, counts, data, recorder, move_distance) -> Run:
    raw = data.get("raw")
    period = float(np.median(raw["period"])) if raw is not None and raw["period"].size else 1.0e-3
    if "truth" in data and data["truth"].shape[0]:
        gt = _by_first_column(data["truth"])
        seq = gt[:, 0].astype(np.int64)
        t = gt[:, 1] if _sim_time(gt[:, 1]) else seq * period
        truth = gt[:, 2:13]
        force = gt[:, 13:16]
        pole = gt[:, 16] > 0.5
        support = gt[:, 17] > 0.5
        source = "ground_truth"
    elif raw is not None and raw["seq"].size:
        order = np.argsort(raw["seq"], kind="stable")
        seq = raw["seq"][order]
        t = raw["stamp"][order] if _sim_time(raw["stamp"]) else seq * period
        truth = force = None
        pole = (raw["flags"][order] & FLAG_POLE_CONTACT) > 0
        support = (raw["flags"][order] & FLAG_ON_SUPPORT) > 0
        source = "state_estimate"
    elif "est" in data and data["est"].shape[0]:
        est_rows = _by_first_column(data["est"])
        seq = est_rows[:, 0].astype(np.int64)
        t = est_rows[:, 1] if _sim_time(est_rows[:, 1]) else seq * period
        truth = force = pole = support = None
        source = "state_estimate"
    else:
        raise ValueError(f"{bag}: no ground_truth, raw_sample or state_estimate messages to analyse")

    estimate = None
    if "est" in data and data["est"].shape[0]:
        e = _by_first_column(data["est"])
        eseq = e[:, 0].astype(np.int64)
        idx = np.searchsorted(eseq, seq)
        ok = (idx < eseq.size) & (eseq[np.minimum(idx, eseq.size - 1)] == seq)
        estimate = np.full((seq.size, 9), np.nan)
        estimate[ok] = e[idx[ok], 2:11]

    if truth is not None:
        position = truth
    else:
        position = np.full((seq.size, 11), np.nan)
        if estimate is not None:
            position[:, [_X, 1, _Y, 3, _Z, 5]] = estimate[:, :6]
        if raw is not None:
            ridx = np.searchsorted(raw["seq"][np.argsort(raw["seq"])], seq)
            rs = {k: v[np.argsort(raw["seq"])] for k, v in raw.items()}
            ridx = np.minimum(ridx, rs["seq"].size - 1)
            position[:, _I] = rs["current"][ridx]
            position[:, _YS], position[:, _ZS] = rs["slider_position"][ridx].T
            position[:, _YS_DOT], position[:, _ZS_DOT] = rs["slider_velocity"][ridx].T

    mode = None
    status = data.get("status")
    if status is not None and status["seq"].size:
        order = np.argsort(status["seq"], kind="stable")
        sseq = status["seq"][order]
        smode = status["mode"][order]
        idx = np.searchsorted(sseq, seq, side="right") - 1
        mode = np.where(idx >= 0, smode[np.maximum(idx, 0)], 0).astype(np.int8)

    run = Run(bag=bag, topics=dict(counts), t=np.asarray(t, float), seq=seq, source=source,
              position=position, truth=truth, force=force, pole_contact=pole, on_support=support,
              estimate=estimate, mode=mode, raw=raw, command=data.get("cmd"), status=status,
              progress=data.get("progress"), recorder=recorder, period=period)
    _reconstruct_events(run, move_distance)
    return run


def _times_of_seqs(run: Run, q: np.ndarray) -> np.ndarray:
    """The time axis at sample seqs ``q`` (the next row at or after each; the last row past the end)."""
    k = np.clip(np.searchsorted(run.seq, q), 0, run.seq.size - 1)
    return run.t[k]


def _latency_receive(run: Run) -> tuple[np.ndarray, np.ndarray]:
    """Per command whose sample is in the bag: receive time of command k minus that of
    sample k (s), and the sample's header stamp (s). For a seq received twice the later
    sample counts. In the order of the commands."""
    raw, cmd = run.raw, run.command
    order = np.argsort(raw["seq"], kind="stable")
    rseq = raw["seq"][order]
    j = np.searchsorted(rseq, cmd["seq"], side="right") - 1
    have = (j >= 0) & (rseq[np.maximum(j, 0)] == cmd["seq"])
    k = order[j[have]]
    return cmd["recv"][have] - raw["recv"][k], cmd["recv"][have] - raw["stamp"][k]


def _reconstruct_events(run: Run, move_distance: float | None) -> None:
    events: list[Event] = []
    requests: list = []
    # mode requests from the transitions of the controller's mode
    if run.mode is not None and run.mode.size:
        for k in (np.nonzero(run.mode[1:] != run.mode[:-1])[0] + 1).tolist():
            m, prev = int(run.mode[k]), int(run.mode[k - 1])
            name = {MODE_LIFTOFF: "levitate", MODE_LANDING: "land", MODE_ESTOP: "estop"}.get(m)
            if name == "levitate" and prev not in (MODE_IDLE,):
                name = None
            if name is not None:
                requests.append((float(run.t[k]), name, True, ""))
                events.append(Event(float(run.t[k]), name, {}))
    # disturbances from the ground truth's external force
    if run.force is not None and run.force.size:
        # runs of samples with one and the same nonzero force: a start where the force
        # becomes nonzero or changes, an end at the next start or zero force
        active = np.any(run.force != 0.0, axis=1)
        n = active.size
        changed = np.ones(n, dtype=bool)
        changed[1:] = np.any(run.force[1:] != run.force[:-1], axis=1) | ~active[:-1]
        starts = np.nonzero(active & changed)[0]
        breaks = np.nonzero(~active | changed)[0]
        for start in starts.tolist():
            j = int(np.searchsorted(breaks, start, side="right"))
            k = int(breaks[j]) if j < breaks.size else n
            t0 = float(run.t[start])
            ended = k < n
            duration = (float(run.t[k]) - t0) if ended else 0.0
            kind = "impulse" if ended and duration < 1.0 else "step"
            events.append(Event(t0, "force", {"kind": kind, "force": run.force[start].tolist(),
                                              "duration": duration}))
    # moves from move_progress (+ controller_status for the distance)
    moves = []
    pr = run.progress
    if pr is not None and pr["stamp"].size:
        ptime = pr["stamp"] if _sim_time(pr["stamp"]) else None
        for mid in np.unique(pr["move_id"]):
            sel = np.nonzero(pr["move_id"] == mid)[0]
            if ptime is None:  # wall-clock stamps: map receive times onto the sample axis
                continue
            t_first = float(ptime[sel[0]])
            running = [k for k in sel if pr["state"][k] == PROGRESS_RUNNING]
            k0 = running[0] if running else sel[0]
            planned_end = float(ptime[k0] + pr["time_left"][k0])
            final_state = int(pr["state"][sel[-1]])
            mv = {"t": t_first, "accepted": True, "reason": "", "move_id": int(mid),
                  "planned_end": planned_end, "duration": planned_end - t_first,
                  "final_state": final_state}
            dist = _move_distance(run, sel, planned_end, move_distance)
            if dist is not None:
                mv["distance"] = dist
            k_start = int(np.searchsorted(run.t, t_first - 1e-9))
            k_start = min(k_start, run.t.size - 1)
            mv["start_slider"] = [float(run.position[k_start, _YS]), float(run.position[k_start, _ZS])]
            moves.append(mv)
            events.append(Event(t_first, "move", {"move_id": int(mid)}))
    events.sort(key=lambda e: e.t)
    run.events = events
    run.moves = moves
    run.requests = requests


def _slider_at(run: Run, stamps: np.ndarray) -> np.ndarray:
    """Measured slider position [ys, zs] at sample stamps (encoder; the truth without raw samples)."""
    raw = run.raw
    if raw is not None and raw["seq"].size and _sim_time(raw["stamp"]):
        order = np.argsort(raw["stamp"], kind="stable")
        rt = raw["stamp"][order]
        k = np.clip(np.searchsorted(rt, stamps - 1e-9), 0, rt.size - 1)
        return raw["slider_position"][order][k]
    k = np.clip(np.searchsorted(run.t, stamps - 1e-9), 0, run.t.size - 1)
    return run.position[k][:, [_YS, _ZS]]


def _move_distance(run: Run, sel: np.ndarray, planned_end: float, override: float | None):
    """Distance of one move from its ``move_progress`` messages.

    The conveyor's reference is ``slider position + position_error`` (the
    error is reference minus position, of the sample the message answers);
    the distance is that reference after the planned end minus at the first
    message. ``override`` (m along y) replaces it.
    """
    if override is not None:
        return [float(override), 0.0]
    pr = run.progress
    stamps = pr["stamp"][sel]
    ref = _slider_at(run, stamps) + pr["position_error"][sel]
    after = np.nonzero(stamps >= planned_end - 1e-9)[0]
    end = after[0] if after.size else len(sel) - 1
    d = ref[end] - ref[0]
    if not np.all(np.isfinite(d)):
        return None
    return [float(d[0]), float(d[1])]


# ----------------------------------------------------------------------------
# metrics


def _axis(value, names):
    v = np.atleast_1d(np.asarray(value, dtype=float))
    return {n: float(v[k]) for k, n in enumerate(names)}


def summary_metrics(run: Run, **options: Any) -> dict:
    """The run's summary: :func:`maglev_analysis.metrics.run_summary` of the bag's histories.

    ``./maglev simulate``, ``./maglev demo`` and ``./maglev analyze`` report
    the same numbers by construction: they all call that function. The
    positions are the ground truth, or on the real rig the state estimate
    (``source`` names which).

    Parameters
    ----------
    run : Run
        The bag's run (:func:`load_run`). Without ``controller_status`` the
        run counts as levitating throughout.
    **options
        The options of :func:`~maglev_analysis.metrics.run_summary`
        (``settling_tolerance``, ``ring_fraction``, ...), with its defaults.

    Returns
    -------
    dict
        The run summary (JSON-ready), plus ``source`` (``"ground_truth"`` or
        ``"state_estimate"``) and ``definitions`` (the dotted name of the
        function that defines the metrics). ``rms_estimation_error_m`` is
        None per axis without both a ground truth and an estimate, and
        ``touched_pole_face`` None without pole-contact data.
    """
    n = run.t.size
    flags = None
    if run.pole_contact is not None:
        flags = run.pole_contact.astype(np.uint32) * FLAG_POLE_CONTACT
        if run.on_support is not None:
            flags |= run.on_support.astype(np.uint32) * FLAG_ON_SUPPORT
    # the estimation error needs the truth: without it the positions are the estimate itself
    estimate = run.estimate if run.truth is not None else None
    mode = run.mode if run.mode is not None else np.full(n, MODE_LEVITATE, dtype=np.int8)
    out = M.run_summary(run.t, run.position, estimate, mode, flags, run.events, run.moves,
                        run.requests, **options)
    out["source"] = run.source
    out["definitions"] = "maglev_analysis.metrics.run_summary"
    return to_jsonable(out)


def extra_metrics(run: Run) -> dict:
    """What only a bag has: deviations, tracking and estimation errors, deadlines, recorder."""
    out: dict[str, Any] = {"topics": run.topics, "samples": int(run.t.size),
                           "duration_s": float(run.t[-1] - run.t[0]) if run.t.size > 1 else 0.0,
                           "period_s": run.period}
    t = run.t
    pos = run.position
    lev = run.mode == MODE_LEVITATE if run.mode is not None else np.ones(t.size, bool)
    dev = {}
    for name, k in (("x", _X), ("y", _Y), ("z", _Z)):
        v = pos[lev, k]
        dev[name] = {"max_abs_m": M.max_abs(v) if v.size else math.nan,
                     "rms_m": M.rms_error(v) if v.size else math.nan}
    out["deviation_while_levitating"] = dev
    if run.truth is not None and run.estimate is not None:
        err = {}
        ok = lev & np.all(np.isfinite(run.estimate), axis=1)
        for name, ti, ei in (("x", _X, 0), ("y", _Y, 2), ("z", _Z, 4), ("x_dot", 1, 1),
                             ("y_dot", 3, 3), ("z_dot", 5, 5)):
            e = run.estimate[ok, ei] - run.truth[ok, ti]
            err[name] = {"rms": M.rms_error(e) if e.size else math.nan,
                         "max_abs": M.max_abs(e) if e.size else math.nan}
        out["estimation_error"] = err
    st = run.status
    if st is not None and st["seq"].size:
        active = st["move_active"]
        te = st["tracking_error"]
        out["tracking_error_m"] = {
            "max_abs_during_moves": _axis(M.max_abs(te[active]), "yz") if active.any() else None,
            "rms_during_moves": _axis(M.rms_error(te[active]), "yz") if active.any() else None,
            "final": _axis(te[-1], "yz"),
        }
        out["late_estimates"] = int(st["late_estimates"][-1])
    out["moves"] = run.moves
    out["events"] = [{"t": e.t, "action": e.action, **e.args} for e in run.events]
    out["deadlines"] = deadline_report(run)
    if run.raw is not None:
        out["flags"] = {"saturated_adc": int(np.count_nonzero(run.raw["flags"] & 1)),
                        "pole_contact": int(np.count_nonzero(run.raw["flags"] & 2)),
                        "link_loss": int(np.count_nonzero(run.raw["flags"] & 8)),
                        "late_command": int(np.count_nonzero(run.raw["flags"] & 16))}
    out["recorder"] = run.recorder
    return out


def deadline_report(run: Run) -> dict:
    """Seq gaps of every stream and the sample -> command latency.

    ``latency_receive_s``: receive time of command k minus receive time of
    sample k, both taken by the recorder (one clock; valid in lockstep and
    real time). ``latency_stamp_s``: receive time of command k minus the
    header stamp of sample k (only when the stamps are on the recorder's
    clock, i.e. real time). The deadline is one period.
    """
    out: dict[str, Any] = {}
    raw, cmd = run.raw, run.command
    if raw is not None:
        out["raw_sample"] = M.sequence_gaps(raw["seq"])
    if run.truth is not None:
        out["ground_truth"] = M.sequence_gaps(run.seq)
    if run.estimate is not None:
        out["state_estimate_missing"] = int(np.count_nonzero(~np.isfinite(run.estimate[:, 0])))
    if cmd is not None:
        out["actuator_command"] = M.sequence_gaps(cmd["seq"])
    if raw is not None and cmd is not None and raw["seq"].size and cmd["seq"].size:
        lat_r, lat_s = _latency_receive(run)
        out["latency_receive_s"] = M.latency_stats(lat_r, deadline=run.period)
        if not _sim_time(raw["stamp"]):
            out["latency_stamp_s"] = M.latency_stats(lat_s, deadline=run.period)
        else:
            out["latency_stamp_s"] = None  # sim-time stamps vs receive clock: not comparable
        out["unanswered_samples"] = int(np.count_nonzero(~np.isin(raw["seq"], cmd["seq"])))
    return out


def to_jsonable(value: Any) -> Any:
    """JSON-ready copy: numpy to Python, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    return value


# ----------------------------------------------------------------------------
# figures


def plot_run(run: Run, directory: os.PathLike | str, fmt: str = "png") -> list[str]:
    """Time histories in the manner of Figs 4.9-4.12 / 5.9-5.36; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    outdir = Path(directory)
    outdir.mkdir(parents=True, exist_ok=True)
    files: list[str] = []
    t = run.t - (run.t[0] if run.t.size else 0.0)
    pos = run.position
    label = "true" if run.source == "ground_truth" else "estimated"

    def save(fig, name):
        path = outdir / f"{name}.{fmt}"
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(str(path))

    def mark_events(ax):
        for e in run.events:
            ax.axvline(e.t - (run.t[0] if run.t.size else 0.0), color="0.7", lw=0.6, ls=":")

    # Figs 4.9/4.10: displacement x, y, z
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, (name, k, ek) in zip(axes, (("x", _X, 0), ("y", _Y, 2), ("z", _Z, 4))):
        ax.plot(t, pos[:, k] * 1e3, lw=0.8, label=label)
        if run.estimate is not None and run.truth is not None:
            ax.plot(t, run.estimate[:, ek] * 1e3, lw=0.6, alpha=0.7, label="estimate")
        ax.set_ylabel(f"{name} [mm]")
        ax.grid(True, lw=0.3)
        mark_events(ax)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title("Ball displacement (x down, y/z relative to the magnet)")
    axes[-1].set_xlabel("time [s]")
    save(fig, "displacement_xyz")

    # Figs 5.9-5.11: slider position / velocity and ball swing during conveyance
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    axes[0].plot(t, pos[:, _YS] * 1e3, lw=0.8, label="ys")
    axes[0].plot(t, pos[:, _ZS] * 1e3, lw=0.8, label="zs")
    if run.status is not None and run.status["seq"].size:
        ts = _times_of_seqs(run, run.status["seq"]) - (run.t[0] if run.t.size else 0)
        axes[0].plot(ts, run.status["slider_reference"][:, 0] * 1e3, lw=0.6, ls="--", label="ys ref")
    axes[0].set_ylabel("slider position [mm]")
    axes[0].legend(loc="best", fontsize=8)
    axes[1].plot(t, pos[:, _YS_DOT] * 1e3, lw=0.8, label="ys'")
    axes[1].plot(t, pos[:, _ZS_DOT] * 1e3, lw=0.8, label="zs'")
    axes[1].set_ylabel("slider velocity [mm/s]")
    axes[1].legend(loc="best", fontsize=8)
    axes[2].plot(t, pos[:, _Y] * 1e3, lw=0.8, label="y")
    axes[2].plot(t, pos[:, _Z] * 1e3, lw=0.8, label="z")
    axes[2].set_ylabel("ball swing [mm]")
    axes[2].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, lw=0.3)
        mark_events(ax)
    axes[0].set_title("Conveyance: slider and ball swing")
    save(fig, "conveyance")

    # coil current and voltage (Figs 4.11/4.12)
    if run.raw is not None or run.truth is not None:
        fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        if run.truth is not None:
            axes[0].plot(t, run.truth[:, _I], lw=0.8, label="true")
        if run.raw is not None:
            tr = _raw_time(run)
            axes[0].plot(tr, run.raw["current"], lw=0.5, alpha=0.7, label="measured")
            axes[1].plot(tr, run.raw["coil_voltage"], lw=0.8)
        axes[0].set_ylabel("coil current [A]")
        axes[0].legend(loc="best", fontsize=8)
        axes[1].set_ylabel("coil voltage [V]")
        axes[1].set_xlabel("time [s]")
        for ax in axes:
            ax.grid(True, lw=0.3)
            mark_events(ax)
        save(fig, "coil")
    if run.raw is not None:
        fig, ax = plt.subplots(figsize=(8, 3.5))
        tr = _raw_time(run)
        for n in range(4):
            ax.plot(tr, run.raw["hall"][:, n], lw=0.5, label=f"h{n + 1}")
        ax.set_ylabel("Hall voltage [V]")
        ax.set_xlabel("time [s]")
        ax.legend(loc="best", fontsize=8, ncol=4)
        ax.grid(True, lw=0.3)
        save(fig, "hall")
    if run.status is not None and run.status["seq"].size:
        fig, ax = plt.subplots(figsize=(8, 3.5))
        ts = _times_of_seqs(run, run.status["seq"]) - (run.t[0] if run.t.size else 0)
        ax.plot(ts, run.status["tracking_error"][:, 0] * 1e3, lw=0.8, label="y")
        ax.plot(ts, run.status["tracking_error"][:, 1] * 1e3, lw=0.8, label="z")
        ax.set_ylabel("tracking error [mm]")
        ax.set_xlabel("time [s]")
        ax.legend(loc="best", fontsize=8)
        ax.grid(True, lw=0.3)
        save(fig, "tracking_error")
    if run.raw is not None and run.command is not None:
        lat = _latency_receive(run)[0]
        if lat.size:
            fig, ax = plt.subplots(figsize=(6, 3.5))
            ax.hist(np.asarray(lat) * 1e3, bins=60)
            ax.axvline(run.period * 1e3, color="r", lw=0.8, label="deadline (one period)")
            ax.set_xlabel("sample -> command latency [ms] (recorder receive times)")
            ax.set_ylabel("count")
            ax.legend(fontsize=8)
            save(fig, "latency")
    return files


def _raw_time(run: Run) -> np.ndarray:
    raw = run.raw
    t0 = run.t[0] if run.t.size else 0.0
    if _sim_time(raw["stamp"]):
        return raw["stamp"] - t0
    return raw["seq"] * run.period - t0


# ----------------------------------------------------------------------------


def analyze(path: os.PathLike | str, plots: os.PathLike | str | None = None,
            namespace: str | None = None, move_distance: float | None = None,
            reader: str = "mcap") -> dict:
    """Load a bag, compute the summary and the bag-only metrics, optionally draw the figures
    (``reader``: see :func:`load_run`)."""
    run = load_run(path, namespace=namespace, move_distance=move_distance, reader=reader)
    report = {"bag": str(path), "summary": summary_metrics(run), "details": extra_metrics(run)}
    if plots is not None:
        report["plots"] = plot_run(run, plots)
    return to_jsonable(report)
