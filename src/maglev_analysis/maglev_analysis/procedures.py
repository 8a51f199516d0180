"""The identification procedures behind ``./maglev identify`` (pure, no ROS).

Each :class:`Procedure` knows the data columns it needs, how to simulate its
experiment (:mod:`maglev_analysis.experiments`), how to fit
(:mod:`maglev_analysis.identify`) and which ``config/plant.yaml`` keys it
identifies. :func:`run` ties them together and returns a JSON-ready result::

    {"procedure": "force", "values": {"k": ..., "X0": ...},
     "config": {"plant": {"k": ..., "X0": ...}},      # YAML snippet of plant.yaml
     "truth": {...}, "relative_error": {...},         # with --simulate
     "details": {...}}

Data files (``--data``): CSV with a header row (columns below, SI units), or
a rosbag2 bag for the time-series procedures (see :func:`columns_from_bag`).

=================  ====================================  ==========================
procedure          columns                               identifies
=================  ====================================  ==========================
force              x, i                                  plant.k, plant.X0
inductance         x, t, e, i   (or x, L)                plant.Q, plant.L0
hall               x, y, z, i, h1, h2, h3, h4            hall.a, b, p, s, q, r  (i: set current)
hall-per-sensor    x, y, z, i, h1, h2, h3, h4            hall.per_sensor.k, H_table_6_2
horizontal         t, y         (or t, z)                plant.k_y, c_y (= k_z, c_z)
slider             f, t, u, ys  (or f, gain, phase_deg)  plant.T
=================  ====================================  ==========================
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from maglev_ros.stamps import stamp_seconds

from . import identify as idf

__all__ = ["PROCEDURES", "Procedure", "columns_from_bag", "read_columns", "run", "write_columns"]


@dataclass(frozen=True)
class Procedure:
    name: str
    summary: str
    columns: tuple[str, ...]
    simulate: Callable[..., dict]
    fit: Callable[[Mapping[str, np.ndarray], Any], dict]
    truth: Callable[[Any], dict]
    section: str  #: the thesis section


# ----------------------------------------------------------------------------
# fits from columns


def _fit_force(d, params):
    p = params.plant
    r = idf.fit_liftoff(d["x"], d["i"], p.m, p.g, p.X1)
    return {"values": {"k": r["k"], "X0": r["X0"]},
            "config": {"plant": {"k": r["k"], "X0": r["X0"]}}, "details": r}


def _fit_inductance(d, params):
    X = params.plant.X
    if "L" in d:
        r = idf.fit_inductance(d["x"], d["L"], X)
    else:
        r = idf.fit_inductance_steps(d["x"], d["t"], d["e"], d["i"], X)
    return {"values": {"Q": r["Q"], "L0": r["L0"]},
            "config": {"plant": {"Q": r["Q"], "L0": r["L0"]}}, "details": r}


def _hall_matrix(d):
    return np.column_stack([d[f"h{n}"] for n in range(1, 5)])


def _fit_hall(d, params):
    r = idf.fit_hall(d["x"], d["y"], d["z"], d["i"], _hall_matrix(d), params.plant.X1)
    keys = [k for k in ("a", "b", "p", "s", "q", "r") if k in r]
    values = {k: r[k] for k in keys}
    return {"values": values, "config": {"hall": dict(values)}, "details": r}


def _fit_hall_per_sensor(d, params):
    r = idf.fit_hall_per_sensor(d["x"], d["y"], d["z"], d["i"], _hall_matrix(d), params.plant.X1)
    k_model = np.asarray(r["k"])
    # plant.yaml keeps Table 6.1's printed signs; per_sensor_yz_sign maps them to the model frame
    sign = params.hall.per_sensor_yz_sign
    k_file = k_model.copy()
    k_file[1:3, :] *= sign
    values = {f"k{j + 1}{n + 1}": float(k_model[j, n]) for j in range(4) for n in range(4)}
    values.update({f"H1{n + 1}": float(r["H1"][n]) for n in range(4)})
    return {"values": values,
            "config": {"hall": {"per_sensor": {"k": k_file.tolist(), "H_table_6_2": list(r["H1"]),
                                               "yz_sign": sign}}},
            "details": {"k_model_frame": k_model.tolist(), "H1": r["H1"], "I1": r["I1"]}}


def _fit_horizontal(d, params):
    axis = "y" if "y" in d else "z"
    r = idf.fit_free_vibration(d["t"], d[axis], params.plant.m)
    values = {"k_y": r["k_y"], "c_y": r["c_y"]}
    # the source sets k_z = k_y and c_z = c_y (same vibration characteristics, Sec. 2.5)
    config = {"plant": {"k_y": r["k_y"], "c_y": r["c_y"], "k_z": r["k_y"], "c_z": r["c_y"]}}
    if axis == "z":
        values = {"k_z": r["k_y"], "c_z": r["c_y"]}
    return {"values": values, "config": config, "details": dict(r, axis=axis)}


def slider_response_points(d: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, float]:
    """Per frequency of a stepped-sine record: (omega, position/command response, dt)."""
    dt = float(np.median(np.diff(d["t"][d["f"] == d["f"][0]])))
    ws, Hs = [], []
    for f in np.unique(d["f"]):
        m = d["f"] == f
        w = 2 * math.pi * float(f)
        U = idf.sine_response(d["t"][m], d["u"][m], w)
        Y = idf.sine_response(d["t"][m], d["ys"][m], w, trend=True)
        if abs(U) > 0 and abs(Y) > 0:
            ws.append(w)
            Hs.append(Y / U)
    return np.asarray(ws), np.asarray(Hs), dt


def _fit_slider(d, params):
    if "gain" in d:
        w = 2 * math.pi * np.asarray(d["f"], float)
        H = np.asarray(d["gain"], float) * np.exp(1j * np.deg2rad(np.asarray(d["phase_deg"], float)))
        r = idf.fit_slider_time_constant(w, H, dt=None)
    else:
        w, H, dt = slider_response_points(d)
        r = idf.fit_slider_time_constant(w, H, dt=dt)
        r["dt"] = dt
    return {"values": {"T": r["T"]}, "config": {"plant": {"T": r["T"]}}, "details": r}


# ----------------------------------------------------------------------------
# truths (the simulator's parameters) and simulations


def _truth_force(params):
    return {"k": params.plant.k, "X0": params.plant.X0}


def _truth_inductance(params):
    return {"Q": params.plant.Q, "L0": params.plant.L0}


def _truth_hall(params):
    h = params.hall
    return {k: getattr(h, k) for k in ("a", "b", "p", "s", "q", "r")}


def _truth_hall_per_sensor(params):
    from maglev_model.hall import SIGN_Y, SIGN_Z, hall_gains, hall_steady_voltages

    k1, k2, k3, k4 = hall_gains(params)
    out = {}
    for n in range(4):
        out[f"k1{n + 1}"] = k1
        out[f"k2{n + 1}"] = float(SIGN_Y[n]) * k2
        out[f"k3{n + 1}"] = float(SIGN_Z[n]) * k3
        out[f"k4{n + 1}"] = k4
    H = hall_steady_voltages(params, "model")
    out.update({f"H1{n + 1}": float(H[n]) for n in range(4)})
    return out


def _truth_horizontal(params):
    return {"k_y": params.plant.k_y, "c_y": params.plant.c_y}


def _truth_slider(params):
    return {"T": params.plant.T}


def _sim(name):
    def simulate(params, seed=0, **kw):
        from . import experiments

        return getattr(experiments, name)(params, seed=seed, **kw)

    return simulate


def _sim_hall(params, seed=0, **kw):
    from . import experiments

    return experiments.hall_sweeps(params, seed=seed, **kw)


PROCEDURES: dict[str, Procedure] = {p.name: p for p in (
    Procedure("force", "k, X0 from lift-off currents vs stage position (2.40)", ("x", "i"),
              _sim("liftoff"), _fit_force, _truth_force, "2.5"),
    Procedure("inductance", "Q, L0 from LR time constants vs position (2.19)", ("x", "t", "e", "i"),
              _sim("lr_steps"), _fit_inductance, _truth_inductance, "2.5"),
    Procedure("hall", "Hall a, b, p, s, q, r (3.17)-(3.20)",
              ("x", "y", "z", "i", "h1", "h2", "h3", "h4"), _sim_hall, _fit_hall, _truth_hall, "3.3"),
    Procedure("hall-per-sensor", "per-sensor linear Hall model (6.1): k_jn, H_1n",
              ("x", "y", "z", "i", "h1", "h2", "h3", "h4"), _sim_hall, _fit_hall_per_sensor,
              _truth_hall_per_sensor, "6.1"),
    Procedure("horizontal", "k_y, c_y from a free horizontal vibration (2.15)", ("t", "y"),
              _sim("free_vibration"), _fit_horizontal, _truth_horizontal, "2.5"),
    Procedure("slider", "slider time constant T from a frequency response (2.23)", ("f", "t", "u", "ys"),
              _sim("slider_sweep"), _fit_slider, _truth_slider, "2.5"),
)}


# ----------------------------------------------------------------------------
# data files


def read_columns(path: os.PathLike | str) -> dict[str, np.ndarray]:
    """CSV with a header row -> {column: float array} (``#`` lines are comments)."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.reader(line for line in fh if line.strip() and not line.startswith("#"))]
    if not rows:
        raise ValueError(f"{path}: empty data file")
    header = [h.strip() for h in rows[0]]
    body = np.array([[float(v) for v in r] for r in rows[1:]], dtype=float).reshape(-1, len(header))
    return {h: body[:, n] for n, h in enumerate(header)}


def write_columns(path: os.PathLike | str, data: Mapping[str, Any], comment: str = "") -> None:
    """Write {column: array} as CSV (the format :func:`read_columns` reads)."""
    names = list(data)
    cols = [np.asarray(data[n], dtype=float).reshape(-1) for n in names]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        if comment:
            for line in comment.splitlines():
                fh.write(f"# {line}\n")
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*cols):
            w.writerow([repr(float(v)) for v in row])


def _stamp(msg) -> float:
    return stamp_seconds(msg.header.stamp)


def _topic(topics, base):
    for t in topics:
        if t == base or t.endswith("/" + base):
            return t
    return None


def columns_from_bag(path: os.PathLike | str, procedure: str, axis: int = 0) -> dict[str, np.ndarray]:
    """Data columns of a time-series procedure from a recorded bag.

    - ``horizontal``: ``t, y`` from ``ground_truth`` (state y) or else
      ``state_estimate`` (header stamps);
    - ``slider``: ``f, t, u, ys`` from ``raw_sample`` (applied slider command
      and encoder position of axis ``axis``); the stepped-sine segments are
      found from the command's zero crossings;
    - ``inductance``: ``x, t, e, i`` from ``raw_sample`` (coil voltage and
      current) with ``x`` from ``ground_truth`` (the ball held still).
    """
    from . import bagio

    topics = set(bagio.topic_counts(path))
    if procedure == "horizontal":
        gt, est = _topic(topics, "ground_truth"), _topic(topics, "state_estimate")
        src = gt or est
        if src is None:
            raise ValueError(f"{path}: no ground_truth or state_estimate topic for the free vibration")
        col = 2  # y is index 2 of both the 11-state and the 9-state (z: 4)
        t, y = [], []
        for _tp, _s, msg in bagio.read_messages(path, [src]):
            t.append(_stamp(msg))
            y.append(float(msg.state[col + 2 * axis]))
        return {"t": np.asarray(t), "y": np.asarray(y)}
    raw = _topic(topics, "raw_sample")
    if raw is None:
        raise ValueError(f"{path}: no raw_sample topic")
    t, u, ys, e, i = [], [], [], [], []
    for _tp, _s, msg in bagio.read_messages(path, [raw]):
        t.append(_stamp(msg))
        u.append(float(msg.slider_command[axis]))
        ys.append(float(msg.slider_position[axis]))
        e.append(float(msg.coil_voltage))
        i.append(float(msg.current))
    t, u, ys, e, i = (np.asarray(v) for v in (t, u, ys, e, i))
    if procedure == "slider":
        f = sine_segments(t, u)
        keep = f > 0
        return {"f": f[keep], "t": t[keep], "u": u[keep], "ys": ys[keep]}
    if procedure == "inductance":
        gt = _topic(topics, "ground_truth")
        if gt is None:
            raise ValueError(f"{path}: inductance from a bag needs ground_truth for the ball position")
        gt_t, gt_x = [], []
        for _tp, _s, msg in bagio.read_messages(path, [gt]):
            gt_t.append(_stamp(msg))
            gt_x.append(float(msg.state[0]))
        x = np.interp(t, np.asarray(gt_t), np.asarray(gt_x))
        return {"x": np.round(x, 6), "t": t, "e": e, "i": i}
    raise ValueError(f"procedure {procedure!r}: a bag holds no data for it; use a CSV file")


def sine_segments(t: np.ndarray, u: np.ndarray, tolerance: float = 0.05) -> np.ndarray:
    """Frequency (Hz) of the stepped-sine segment each sample belongs to (0 = none).

    Upward zero crossings of ``u`` (interpolated between samples) give the
    periods; consecutive periods within ``tolerance`` of their running median
    form a segment (at least 3 periods), whose frequency is the number of
    periods over the time from its first to its last crossing.
    """
    t = np.asarray(t, dtype=float)
    u = np.asarray(u, dtype=float)
    s = np.sign(u)
    up = np.nonzero((s[:-1] <= 0) & (s[1:] > 0))[0] + 1
    f = np.zeros_like(t)
    if up.size < 4:
        return f
    u0, u1 = u[up - 1], u[up]
    tc = t[up - 1] + (t[up] - t[up - 1]) * (-u0) / np.where(u1 - u0 == 0, 1.0, u1 - u0)
    periods = np.diff(tc)
    start = 0
    n = 1
    while n <= len(periods):
        med = np.median(periods[start:n])
        if n == len(periods) or abs(periods[n] - med) > tolerance * med:
            if n - start >= 3:
                freq = (n - start) / (tc[n] - tc[start])
                f[up[start]:up[n]] = freq
            # the period across a change of tone belongs to neither tone
            start = n + 1
            n = start + 1
            continue
        n += 1
    return f


# ----------------------------------------------------------------------------


def run(name: str, params, data: Mapping[str, np.ndarray] | None = None, simulate: bool = False,
        seed: int = 0, sim_kwargs: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Run procedure ``name`` on ``data`` (columns) or on a simulated experiment."""
    if name not in PROCEDURES:
        raise ValueError(f"procedure = {name!r}: expected one of {sorted(PROCEDURES)}")
    proc = PROCEDURES[name]
    if data is None:
        if not simulate:
            raise ValueError("no data: give a data file or simulate")
        data = proc.simulate(params, seed=seed, **dict(sim_kwargs or {}))
    else:
        needed = [c for c in proc.columns if c not in data]
        alt = {"inductance": ("x", "L"), "horizontal": ("t", "z"), "slider": ("f", "gain", "phase_deg")}
        if needed and not (name in alt and all(c in data for c in alt[name])):
            raise ValueError(f"{name} data: missing columns {needed} (has {sorted(data)})")
    result = proc.fit(data, params)
    out = {"procedure": name, "summary": proc.summary, "section": proc.section, **result}
    if simulate:
        truth = proc.truth(params)
        out["truth"] = {k: v for k, v in truth.items() if k in result["values"]}
        out["relative_error"] = idf.relative_errors(result["values"], out["truth"])
        out["seed"] = seed
    out["data"] = data
    return out


def jsonable(value: Any) -> Any:
    """Plain JSON types (numpy arrays to lists, non-finite floats to None)."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    return value


def merge_config(snippets: list[Mapping[str, Any]]) -> dict[str, Any]:
    """Deep-merge YAML snippets of several procedures."""
    out: dict[str, Any] = {}

    def merge(dst, src):
        for k, v in src.items():
            if isinstance(v, Mapping) and isinstance(dst.get(k), dict):
                merge(dst[k], v)
            elif isinstance(v, Mapping):
                dst[k] = {}
                merge(dst[k], v)
            else:
                dst[k] = v

    for s in snippets:
        merge(out, s)
    return out


def config_yaml(config: Mapping[str, Any], header: str = "") -> str:
    """YAML text of a config snippet (floats with a dot and signed exponent, as plant.yaml wants)."""
    lines = [f"# {h}" for h in header.splitlines()] if header else []

    def fmt(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, np.integer)):
            return str(int(v))
        if isinstance(v, (float, np.floating)):
            return f"{float(v):.6e}"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        return str(v)

    def emit(d, indent):
        for k, v in d.items():
            if isinstance(v, Mapping):
                lines.append(" " * indent + f"{k}:")
                emit(v, indent + 2)
            else:
                lines.append(" " * indent + f"{k}: {fmt(v)}")

    emit(config, 0)
    return "\n".join(lines) + "\n"


def load_data(path: os.PathLike | str, procedure: str) -> dict[str, np.ndarray]:
    """Columns from a CSV file or a rosbag2 bag (directory or .mcap/.db3 file)."""
    p = Path(path)
    if p.is_dir() or p.suffix in (".mcap", ".db3"):
        return columns_from_bag(p, procedure)
    return read_columns(p)
