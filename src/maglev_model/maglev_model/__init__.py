"""Plant parameters, validation, non-linear and linear plant, Hall models, discretisation and design maths (LQR, Kalman, delay); no ROS.

Modules: :mod:`~maglev_model.validation` (boundary checks),
:mod:`~maglev_model.signals` (names, units, indices),
:mod:`~maglev_model.params` (parameters, plant.yaml),
:mod:`~maglev_model.dynamics` (non-linear model), :mod:`~maglev_model.hall`
(Hall models), :mod:`~maglev_model.linear` (A_p, B_p, C_p, ZOH, delay, PBH),
:mod:`~maglev_model.synthesis` (LQR, Kalman, Van Loan).
"""

from .params import (
    HallParams,
    MechanicsOptions,
    ModelParams,
    PlantParams,
    default_params,
    default_params_path,
    load_params,
    params_from_dict,
)
from .validation import ParameterError, ParameterTypeError

__all__ = [
    "HallParams",
    "MechanicsOptions",
    "ModelParams",
    "ParameterError",
    "ParameterTypeError",
    "PlantParams",
    "default_params",
    "default_params_path",
    "load_params",
    "params_from_dict",
]
