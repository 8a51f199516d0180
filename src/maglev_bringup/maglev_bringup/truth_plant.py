"""The simulated rig's own plant (the "truth plant"), apart from the design plant (pure, no ROS).

The estimator and the controller design from their plant file
(``config/plant.yaml`` unless told otherwise); the simulated rig may run a
different plant: ``--plant FILE`` (a complete plant file, ``plant.yaml``
format) and/or ``--perturb NAME=FACTOR`` (repeatable), which multiplies one
parameter of that plant or of its Hall model (3.16). This module parses and
checks the perturbations, builds the perturbed :class:`ModelParams`, writes
it as a plant file (what the ``sim`` node and the board emulator read:
their ``plant_file``) and names its differences from the design plant.

Perturbable parameters: the identified plant constants of Table 2.1 (``X1``
is the reference gap, ``g`` gravity and ``I1`` a cross-check, so they are
not plant errors) and the Hall model constants of Table 3.3.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from maglev_model.params import ModelParams, load_params, params_to_dict
from maglev_model.validation import ParameterError, check_positive

__all__ = [
    "HALL_PARAMETERS",
    "PARAMETERS",
    "PLANT_PARAMETERS",
    "TruthPlant",
    "differences",
    "parse_perturbations",
    "perturb",
    "truth_plant",
    "write_plant_file",
]

#: Table 2.1 constants a ``--perturb`` may scale (section ``plant`` of plant.yaml).
PLANT_PARAMETERS = ("m", "k", "X0", "Q", "L0", "R", "k_y", "c_y", "k_z", "c_z", "T")
#: Hall model (3.16) constants a ``--perturb`` may scale (section ``hall``, Table 3.3).
HALL_PARAMETERS = ("a", "b", "p", "s", "q", "r")
#: Every perturbable name, plant first.
PARAMETERS = PLANT_PARAMETERS + HALL_PARAMETERS


def parse_perturbations(items: Iterable[str]) -> dict[str, float]:
    """``NAME=FACTOR`` strings (``--perturb``) as ``{name: factor}``.

    Parameters
    ----------
    items : iterable of str
        Each ``NAME=FACTOR``: NAME one of :data:`PARAMETERS`, FACTOR a finite
        number > 0 (the multiplier of that parameter, -).

    Returns
    -------
    dict
        ``{name: factor}`` in the order given.

    Raises
    ------
    ParameterError
        naming the item and the rule: no ``=``, an unknown name, a factor
        that is not a number or not > 0, a name given twice.
    """
    out: dict[str, float] = {}
    for item in items:
        name, sep, text = str(item).partition("=")
        name = name.strip()
        if not sep or not name:
            raise ParameterError(f"--perturb {item!r}: expected NAME=FACTOR")
        if name not in PARAMETERS:
            raise ParameterError(f"--perturb {name} = {text.strip()!r}: expected NAME one of "
                                 f"{', '.join(PARAMETERS)}")
        if name in out:
            raise ParameterError(f"--perturb {name} = {text.strip()!r}: expected each name once "
                                 f"(already {name} = {out[name]!r})")
        try:
            factor = float(text)
        except ValueError:
            raise ParameterError(f"--perturb {name} = {text.strip()!r}: expected a finite "
                                 "factor > 0") from None
        out[name] = check_positive(f"--perturb {name}", factor)
    return out


def perturb(params: ModelParams, factors: Mapping[str, float]) -> ModelParams:
    """``params`` with each named parameter multiplied by its factor.

    Parameters
    ----------
    params : ModelParams
        The plant to perturb.
    factors : mapping
        ``{name: factor}``, names of :data:`PARAMETERS`, factors > 0 (-).

    Returns
    -------
    ModelParams
        A new, validated plant (the constructors' checks apply, so a factor
        that makes a parameter unphysical raises ``ParameterError``).
    """
    plant, hall = {}, {}
    for name, factor in factors.items():
        factor = check_positive(f"perturb {name}", factor)
        if name in PLANT_PARAMETERS:
            plant[name] = getattr(params.plant, name) * factor
        elif name in HALL_PARAMETERS:
            hall[name] = getattr(params.hall, name) * factor
        else:
            raise ParameterError(f"perturb {name} = {factor!r}: expected NAME one of {', '.join(PARAMETERS)}")
    return replace(params, plant=replace(params.plant, **plant), hall=replace(params.hall, **hall))


def differences(design: ModelParams, truth: ModelParams) -> dict[str, dict[str, float]]:
    """The perturbable parameters in which ``truth`` differs from ``design``.

    Returns
    -------
    dict
        ``{name: {"design": value, "truth": value, "factor": truth/design}}``
        (SI units of plant.yaml) for each name of :data:`PARAMETERS` whose
        values differ, plus ``I_eq`` (A, the equilibrium current (2.31)) when
        it differs: what the truth plant needs to hold the ball at the
        reference gap.
    """
    out: dict[str, dict[str, float]] = {}
    rows = [(n, getattr(design.plant, n), getattr(truth.plant, n)) for n in PLANT_PARAMETERS]
    rows += [(n, getattr(design.hall, n), getattr(truth.hall, n)) for n in HALL_PARAMETERS]
    rows.append(("I_eq", design.plant.I_eq, truth.plant.I_eq))
    for name, d, t in rows:
        if d != t:
            out[name] = {"design": float(d), "truth": float(t),
                         "factor": float(t / d) if d != 0.0 else math.inf}
    others = [n for n in ("g", "X1") if getattr(design.plant, n) != getattr(truth.plant, n)]
    for name in others:
        d, t = getattr(design.plant, name), getattr(truth.plant, name)
        out[name] = {"design": float(d), "truth": float(t), "factor": float(t / d)}
    return out


def write_plant_file(params: ModelParams, path: str | Path) -> Path:
    """Write ``params`` as a plant file (``plant.yaml`` format) at ``path``; returns the path."""
    import yaml

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    header = ("# Truth plant of a simulated rig (maglev_bringup.truth_plant): the plant the\n"
              "# simulator runs, apart from the design plant of the estimator and controller.\n")
    path.write_text(header + yaml.safe_dump(params_to_dict(params), sort_keys=False), encoding="utf-8")
    return path


class TruthPlant:
    """The design plant, the simulated rig's plant and how they differ.

    Parameters
    ----------
    design : ModelParams
        The plant the estimator and controller design from.
    truth : ModelParams
        The plant the simulated rig runs.
    plant_file : str
        The ``--plant`` file ("" = the design plant's).
    factors : mapping
        The ``--perturb`` factors applied on top of it.
    """

    def __init__(self, design: ModelParams, truth: ModelParams, plant_file: str = "",
                 factors: Mapping[str, float] | None = None):
        self.design = design
        self.truth = truth
        self.plant_file = str(plant_file or "")
        self.factors = dict(factors or {})

    @property
    def differs(self) -> bool:
        """True when the rig's plant is not the design plant."""
        return bool(self.plant_file or self.factors) and self.truth != self.design

    def as_dict(self) -> dict[str, Any]:
        """JSON block ``truth_plant``: ``plant_file``, ``perturb`` and ``differences``."""
        return {"plant_file": self.plant_file or None, "perturb": dict(self.factors),
                "differences": differences(self.design, self.truth)}

    def file_for(self, directory: str | Path) -> str:
        """A plant file of the truth plant for a node's ``plant_file`` ("" = the design plant).

        The unperturbed ``--plant`` file is used as it is; a perturbed plant is
        written to ``directory/truth_plant.yaml``.
        """
        if not self.factors:
            return self.plant_file
        return str(write_plant_file(self.truth, Path(directory) / "truth_plant.yaml"))


def truth_plant(plant_file: str | None = None, perturbations: Sequence[str] | Mapping[str, float] = (),
                design: ModelParams | None = None) -> TruthPlant:
    """The :class:`TruthPlant` of ``--plant`` and ``--perturb``.

    Parameters
    ----------
    plant_file : str, optional
        ``--plant FILE``: the rig's plant file (None/"" = the design plant).
    perturbations : sequence of str or mapping
        ``--perturb NAME=FACTOR`` items (or the parsed ``{name: factor}``).
    design : ModelParams, optional
        The design plant (default: :func:`maglev_model.params.load_params`).

    Raises
    ------
    ParameterError
        a bad file or perturbation (the message names it and the rule).
    """
    design = load_params() if design is None else design
    factors = (dict(perturbations) if isinstance(perturbations, Mapping)
               else parse_perturbations(perturbations))
    base = load_params(plant_file) if plant_file else design
    truth = perturb(base, factors) if factors else base
    return TruthPlant(design, truth, plant_file or "", factors)


def add_arguments(parser: Any) -> None:
    """``--plant FILE`` and ``--perturb NAME=FACTOR`` on an ``argparse`` parser (simulate, demo)."""
    parser.add_argument("--plant", default=None, metavar="FILE",
                        help="plant file of the simulated rig only (plant.yaml format); the estimator "
                             "and controller keep designing from their own plant file")
    parser.add_argument("--perturb", action="append", default=[], metavar="NAME=FACTOR",
                        help="multiply one parameter of the simulated rig's plant or Hall model by "
                             f"FACTOR > 0 (NAME: {', '.join(PARAMETERS)}); repeatable")


def from_arguments(args: Any) -> TruthPlant | None:
    """The :class:`TruthPlant` of parsed ``--plant``/``--perturb`` (None when neither is given).

    Raises ``ParameterError`` naming a bad file or perturbation.
    """
    if not getattr(args, "plant", None) and not getattr(args, "perturb", None):
        return None
    return truth_plant(args.plant, args.perturb)
