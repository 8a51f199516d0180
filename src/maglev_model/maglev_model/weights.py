"""Diagonal weights of a loop design, read from a node's parameter file (pure, no rclpy).

Both designs of the loop are set the same way: the controller's LQR
(``config/controller.yaml``: ``lqr.q_diag``, ``lqr.r_diag``, (4.22)) and the
estimator's Kalman filter (``config/estimator.yaml``: ``kalman.q_diag``,
``kalman.r_diag``, (4.23)) each take the diagonal of a state weight Q on the
9 states of xp, the diagonal of a second, strictly positive weight R, the
period ``loop_period`` they are designed for and the ``plant_file`` they are
designed on (Table 4.1). :class:`DiagonalWeights` holds, checks and reads
these once; a design subclasses it with its parameter prefix, the size of R
and its own file (``maglev_control.design.ControllerWeights``,
``maglev_estimator.design.EstimatorWeights``), and adds its own fields, each
read from the flat ROS parameter name in its ``metadata["key"]``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, ClassVar, TypeVar

import numpy as np

from .params import config_path, load_ros_parameters
from .signals import N_STATES
from .validation import check_diagonal_weights, check_positive, check_string, require_key

__all__ = ["DiagonalWeights"]

W = TypeVar("W", bound="DiagonalWeights")


@dataclass(frozen=True)
class DiagonalWeights:
    """Diagonals of Q and R, the design period and the plant file of one loop design.

    Attributes
    ----------
    q_diag : tuple of float
        Diagonal of Q on xp (9 entries, each finite and >= 0); read from
        ``<PREFIX>.q_diag``.
    r_diag : tuple of float
        Diagonal of R (``R_SIZE`` entries, each finite and > 0); read from
        ``<PREFIX>.r_diag``.
    loop_period : float
        Period dt the design is made for (s, > 0).
    plant_file : str
        plant.yaml path ("" = the installed/repository default).
    """

    #: Parameter namespace of the weights (``lqr``, ``kalman``).
    PREFIX: ClassVar[str] = ""
    #: Number of entries of ``r_diag``.
    R_SIZE: ClassVar[int] = 0
    #: File read by :meth:`load` when no path is given (in ``config/``).
    CONFIG_FILE: ClassVar[str] = ""
    #: Name of the file in error messages (``controller_file``, ...).
    FILE_PARAMETER: ClassVar[str] = "params_file"

    q_diag: tuple[float, ...] = field(metadata={"key": "{prefix}.q_diag"})
    r_diag: tuple[float, ...] = field(metadata={"key": "{prefix}.r_diag"})
    loop_period: float = 1.0e-3
    plant_file: str = ""

    def __post_init__(self) -> None:
        q = check_diagonal_weights(f"{self.PREFIX}.q_diag", self.q_diag, N_STATES)
        r = check_diagonal_weights(f"{self.PREFIX}.r_diag", self.r_diag, self.R_SIZE, strictly_positive=True)
        object.__setattr__(self, "q_diag", tuple(float(v) for v in q))
        object.__setattr__(self, "r_diag", tuple(float(v) for v in r))
        object.__setattr__(self, "loop_period", check_positive("loop_period", self.loop_period, "s"))
        object.__setattr__(self, "plant_file", check_string("plant_file", self.plant_file or ""))

    @property
    def Q(self) -> np.ndarray:
        """Q = diag(q_diag) (9 x 9)."""
        return np.diag(self.q_diag)

    @property
    def R(self) -> np.ndarray:
        """R = diag(r_diag) (R_SIZE x R_SIZE)."""
        return np.diag(self.r_diag)

    @classmethod
    def from_dict(cls: type[W], flat: Mapping[str, Any]) -> W:
        """Weights from flat ROS parameter names (``lqr.q_diag`` ...); other keys are ignored.

        A field without a default must be present (``ParameterError`` naming the key);
        the others take their default.
        """
        values: dict[str, Any] = {}
        for f in fields(cls):
            key = f.metadata.get("key", f.name).format(prefix=cls.PREFIX)
            if f.default is MISSING:
                values[f.name] = require_key(flat, key)
            elif key in flat:
                values[f.name] = flat[key]
        return cls(**values)

    @classmethod
    def load(cls: type[W], path: Any = None) -> W:
        """Read the node's parameter file (``None`` or "" = the installed/repo ``config/<CONFIG_FILE>``)."""
        if path is None or str(path) == "":
            path = config_path(cls.CONFIG_FILE)
        return cls.from_dict(load_ros_parameters(path, cls.FILE_PARAMETER))
