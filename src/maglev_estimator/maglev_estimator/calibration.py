"""Steady Hall voltage calibration (SPEC section 9, Table 6.3), pure parts.

The source re-measured H11..H14 while the ball levitated under LQI
constant-current control: with the current held at I_eq the force balance
puts the ball at the equilibrium gap, so the mean Hall voltages *are* the
steady voltages. :class:`HallAverager` accumulates the samples (O(1) per
sample), :func:`steady_hall_voltages` corrects the small residual current
offset to first order, :func:`calibration_refusal` says why a calibration may
not start, :func:`updated_plant_text` rewrites the ``H1`` line of the plant
YAML (comments and layout kept) and :func:`write_calibration` writes it after
keeping a timestamped copy of the old file.
"""

from __future__ import annotations

import datetime as _dt
import math
import re
import shutil
from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = [
    "HallAverager",
    "calibration_refusal",
    "steady_hall_voltages",
    "updated_plant_text",
    "write_calibration",
]

#: ControllerStatus.MODE_LEVITATE (maglev_msgs); the node checks they agree.
MODE_LEVITATE = 2


def calibration_refusal(status: Any, duration: float, max_duration: float = 600.0) -> str:
    """Reason to refuse a calibration request, "" when it may start.

    ``status``: the last ``ControllerStatus`` (or None if none arrived); the
    ball must levitate (mode LEVITATE) under the "lqi" law.
    """
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and 0.0 < duration <= max_duration):
        return f"duration = {duration!r}: expected 0 < duration <= {max_duration} s"
    if status is None:
        return "no controller_status received: the controller must report LEVITATE with law 'lqi'"
    if int(status.mode) != MODE_LEVITATE:
        name = getattr(status, "mode_name", "") or str(status.mode)
        return f"controller mode = {name!r}: expected LEVITATE (the ball must levitate)"
    if str(status.levitation_law) != "lqi":
        return (f"levitation_law = {status.levitation_law!r}: expected 'lqi' (constant-current "
                "control keeps the ball at the equilibrium gap, SPEC section 9)")
    if getattr(status, "faults", None):
        return f"controller reports faults: {list(status.faults)}"
    return ""


class HallAverager:
    """Running sums of the Hall voltages and the current (no buffers)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.n = 0
        self._sum = np.zeros(5)
        self._sq = np.zeros(5)
        self._shift = None  # first sample: numerically stable variance

    def add(self, current: float, hall: Sequence[float]) -> None:
        v = np.array([current, hall[0], hall[1], hall[2], hall[3]], dtype=float)
        if self._shift is None:
            self._shift = v.copy()
        d = v - self._shift
        self._sum += d
        self._sq += d * d
        self.n += 1

    @property
    def mean(self) -> np.ndarray:
        """[i, h1..h4] means."""
        if self.n == 0:
            return np.full(5, np.nan)
        return self._shift + self._sum / self.n

    @property
    def std(self) -> np.ndarray:
        if self.n < 2:
            return np.full(5, np.nan)
        m = self._sum / self.n
        return np.sqrt(np.maximum(self._sq / self.n - m * m, 0.0) * self.n / (self.n - 1))


def steady_hall_voltages(hall_mean: Sequence[float], current_mean: float, I_eq: float,
                         hall_rows: Any, A: Any, B: Any) -> np.ndarray:
    """H1n from the means, corrected to the equilibrium current.

    LQI holds the mean current at I_eq, but a residual ``di = current_mean - I_eq``
    shifts the steady state: ``x_ss = -A^-1 B_e w`` with the voltage that keeps
    ``i = di`` (linear model), and the Hall voltages by ``C_h x_ss``. The
    correction ``H1n = mean(h_n) - C_h x_ss`` is first order (tiny when LQI has
    converged); pass ``hall_rows`` (4, 9) from ``maglev_model.hall.hall_rows``.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    Ch = np.asarray(hall_rows, dtype=float)
    di = float(current_mean) - float(I_eq)
    x_unit = -np.linalg.solve(A, B[:, 0])  # steady state per volt of e
    x_ss = x_unit * (di / x_unit[6]) if abs(x_unit[6]) > 0 else np.zeros(A.shape[0])
    return np.asarray(hall_mean, dtype=float) - Ch @ x_ss


_H1_LINE = re.compile(r"^(?P<indent>[ \t]+)H1:[ \t]*\[[^\]\n]*\](?P<rest>.*)$", re.MULTILINE)


def updated_plant_text(text: str, hall: Sequence[float], stamp: str, source: str = "estimator/calibrate") -> str:
    """The plant YAML ``text`` with ``hall.H1`` set to ``hall`` (4 values, V).

    Only the ``H1: [...]`` line inside the top-level ``hall:`` section changes;
    its comment says where the values came from. Everything else (comments,
    order, the Table 3.3/6.x values kept for reference) is untouched.
    Raises ValueError when the file has no such line or the values are bad.
    """
    values = [float(v) for v in hall]
    if len(values) != 4 or not all(math.isfinite(v) and 0.0 < v < 10.0 for v in values):
        raise ValueError(f"hall = {list(hall)!r}: expected 4 finite voltages in (0, 10) V")
    start = re.search(r"^hall:[ \t]*(#.*)?$", text, re.MULTILINE)
    if start is None:
        raise ValueError("plant file: expected a top-level 'hall:' section")
    nxt = re.search(r"^[A-Za-z_]", text[start.end():], re.MULTILINE)
    end = start.end() + (nxt.start() if nxt else len(text) - start.end())
    section = text[start.end():end]
    matches = list(_H1_LINE.finditer(section))
    if len(matches) != 1:
        raise ValueError("plant file: expected exactly one 'H1: [...]' line in the 'hall:' section")
    m = matches[0]
    line = (f"{m.group('indent')}H1: [{', '.join(f'{v:.5f}' for v in values)}]"
            f"   # steady voltages H11..H14 (V), measured by {source} at {stamp} (LQI, SPEC 9)")
    section = section[:m.start()] + line + section[m.end():]
    return text[:start.end()] + section + text[end:]


def write_calibration(path: str | Path, hall: Sequence[float], now: _dt.datetime | None = None,
                      validate=None) -> tuple[Path, Path]:
    """Write ``hall`` as H11..H14 into the plant file at ``path``.

    The old file is first copied to ``<name>.<YYYYmmdd-HHMMSS>.bak`` beside it.
    ``validate(text)`` (optional) must accept the new text (e.g. parse it with
    ``maglev_model.params.params_from_dict``) before anything is written.
    Returns ``(written, backup)``.
    """
    path = Path(path)
    now = now or _dt.datetime.now()
    stamp = now.strftime("%Y%m%d-%H%M%S")
    old = path.read_text(encoding="utf-8")
    new = updated_plant_text(old, hall, now.isoformat(timespec="seconds"))
    if validate is not None:
        validate(new)
    backup = path.with_name(f"{path.name}.{stamp}.bak")
    n = 1
    while backup.exists():
        backup = path.with_name(f"{path.name}.{stamp}-{n}.bak")
        n += 1
    shutil.copy2(path, backup)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(new, encoding="utf-8")
    tmp.replace(path)
    return path, backup
