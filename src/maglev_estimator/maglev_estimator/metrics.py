"""Estimation-error metrics against ground truth (pure).

``./maglev simulate`` reports ``rms_estimation_error_m`` from
:func:`rms_estimation_error`; :func:`error_table` puts measured and predicted
errors of several observer variants side by side.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from maglev_model.signals import NLState, State

__all__ = ["ErrorRow", "error_table", "format_error_table", "position_errors", "rms_estimation_error"]

_POS_LINEAR = (State.X, State.Y, State.Z)
_POS_NL = (NLState.X, NLState.Y, NLState.Z)


def position_errors(truth_states: Any, estimates: Any) -> np.ndarray:
    """Estimated minus true ball position (N, 3) in m.

    ``truth_states``: (N, 11) simulator states (GroundTruth.state) or (N, 9)
    linear deviation states; ``estimates``: (N, 9) StateEstimate.state.
    """
    truth = np.atleast_2d(np.asarray(truth_states, dtype=float))
    est = np.atleast_2d(np.asarray(estimates, dtype=float))
    if truth.shape[0] != est.shape[0]:
        raise ValueError(f"truth rows = {truth.shape[0]}: expected as many as estimates ({est.shape[0]})")
    cols = _POS_NL if truth.shape[1] == 11 else _POS_LINEAR
    if truth.shape[1] not in (9, 11) or est.shape[1] != 9:
        raise ValueError(f"shapes = {truth.shape}, {est.shape}: expected (N, 11 or 9) and (N, 9)")
    return est[:, list(_POS_LINEAR)] - truth[:, list(cols)]


def rms_estimation_error(truth_states: Any, estimates: Any) -> np.ndarray:
    """RMS of the position estimation error per axis [x, y, z] (m)."""
    err = position_errors(truth_states, estimates)
    return np.sqrt(np.mean(err * err, axis=0))


@dataclass(frozen=True)
class ErrorRow:
    name: str
    rms: tuple[float, float, float]  #: measured RMS error x, y, z (m)
    predicted: tuple[float, float, float]  #: filter's own steady-state 1-sigma x, y, z (m)
    limit: tuple[float, float, float] | None = None  #: acceptance limits (m), if any

    @property
    def passed(self) -> bool | None:
        if self.limit is None:
            return None
        return all(r <= lim for r, lim in zip(self.rms, self.limit))


def error_table(results: Mapping[str, Mapping[str, Sequence[float]]]) -> list[ErrorRow]:
    """Rows from ``{name: {"rms": (3,), "predicted": (3,), "limit": (3,) optional}}``."""
    rows = []
    for name, r in results.items():
        limit = r.get("limit")
        rows.append(ErrorRow(name, tuple(float(v) for v in r["rms"]),
                             tuple(float(v) for v in r["predicted"]),
                             None if limit is None else tuple(float(v) for v in limit)))
    return rows


def format_error_table(rows: Sequence[ErrorRow]) -> str:
    """Measured RMS and predicted 1-sigma side by side, in micrometres."""
    out = [f"{'observer':<28} {'rms x':>7} {'rms y':>7} {'rms z':>7} | {'pred x':>7} {'pred y':>7} "
           f"{'pred z':>7} | limits (um)"]
    for r in rows:
        lim = "" if r.limit is None else " ".join(f"{v * 1e6:.0f}" for v in r.limit) + (
            "  ok" if r.passed else "  FAIL")
        out.append(f"{r.name:<28} " + " ".join(f"{v * 1e6:7.1f}" for v in r.rms) + " | "
                   + " ".join(f"{v * 1e6:7.1f}" for v in r.predicted) + f" | {lim}")
    return "\n".join(out)
