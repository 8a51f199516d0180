"""Named signals of the levitation plant: order, size and SI unit.

Declared once here (docs/architecture.md, "Coordinates, signals, units").
Thesis frame (SPEC section 2): ``x`` vertical, positive **downward** from the
nominal levitation point (gap = X1 + x); ``y``, ``z`` horizontal ball
displacement relative to the magnet axis; ``ys``, ``zs`` slider positions.

Linear model (2.39), (3.24), deviations from the equilibrium:

- state  ``xp`` (9): ``[x, x_dot, y, y_dot, z, z_dot, i, ys_dot, zs_dot]``
- input  ``up`` (3): ``[e, uy, uz]``
- output ``yp`` (7): ``[i, h1, h2, h3, h4, ys_dot, zs_dot]``

Non-linear simulator state (11): ``[x, x_dot, y, y_dot, z, z_dot, i, ys,
ys_dot, zs, zs_dot]`` with ``i`` the absolute coil current and the input
``[e, uy, uz]`` with ``e`` the absolute coil voltage.

The index enums are ``IntEnum`` so they index numpy arrays directly:
``xp[State.I]``.
"""

from __future__ import annotations

from enum import IntEnum
from types import MappingProxyType

__all__ = [
    "INPUT_NAMES",
    "INPUT_UNITS",
    "Input",
    "NL_STATE_NAMES",
    "NL_STATE_UNITS",
    "NLState",
    "N_INPUTS",
    "N_NL_STATES",
    "N_OUTPUTS",
    "N_STATES",
    "OUTPUT_NAMES",
    "OUTPUT_UNITS",
    "Output",
    "STATE_NAMES",
    "STATE_UNITS",
    "State",
    "HALL_OUTPUTS",
    "NL_TO_LINEAR",
]

#: Linear state ``xp`` (2.39), deviations from the equilibrium.
STATE_NAMES: tuple[str, ...] = (
    "x", "x_dot", "y", "y_dot", "z", "z_dot", "i", "ys_dot", "zs_dot",
)
#: Input ``up`` (2.39): coil voltage deviation, slider velocity commands.
INPUT_NAMES: tuple[str, ...] = ("e", "uy", "uz")
#: Output ``yp`` (3.24): current, four Hall voltages, slider velocities.
OUTPUT_NAMES: tuple[str, ...] = ("i", "h1", "h2", "h3", "h4", "ys_dot", "zs_dot")
#: Non-linear simulator state, absolute current, slider positions included.
NL_STATE_NAMES: tuple[str, ...] = (
    "x", "x_dot", "y", "y_dot", "z", "z_dot", "i", "ys", "ys_dot", "zs", "zs_dot",
)

N_STATES = len(STATE_NAMES)
N_INPUTS = len(INPUT_NAMES)
N_OUTPUTS = len(OUTPUT_NAMES)
N_NL_STATES = len(NL_STATE_NAMES)

_UNITS = {
    "x": "m", "x_dot": "m/s", "y": "m", "y_dot": "m/s", "z": "m", "z_dot": "m/s",
    "i": "A", "ys": "m", "ys_dot": "m/s", "zs": "m", "zs_dot": "m/s",
    "e": "V", "uy": "m/s", "uz": "m/s",
    "h1": "V", "h2": "V", "h3": "V", "h4": "V",
}

STATE_UNITS = MappingProxyType({n: _UNITS[n] for n in STATE_NAMES})
INPUT_UNITS = MappingProxyType({n: _UNITS[n] for n in INPUT_NAMES})
OUTPUT_UNITS = MappingProxyType({n: _UNITS[n] for n in OUTPUT_NAMES})
NL_STATE_UNITS = MappingProxyType({n: _UNITS[n] for n in NL_STATE_NAMES})


class State(IntEnum):
    """Index into the linear state ``xp``."""

    X = 0
    X_DOT = 1
    Y = 2
    Y_DOT = 3
    Z = 4
    Z_DOT = 5
    I = 6  # noqa: E741 - the thesis' name for the coil current
    YS_DOT = 7
    ZS_DOT = 8


class Input(IntEnum):
    """Index into the input ``up``."""

    E = 0
    UY = 1
    UZ = 2


class Output(IntEnum):
    """Index into the output ``yp``."""

    I = 0  # noqa: E741
    H1 = 1
    H2 = 2
    H3 = 3
    H4 = 4
    YS_DOT = 5
    ZS_DOT = 6


class NLState(IntEnum):
    """Index into the 11-element non-linear simulator state."""

    X = 0
    X_DOT = 1
    Y = 2
    Y_DOT = 3
    Z = 4
    Z_DOT = 5
    I = 6  # noqa: E741
    YS = 7
    YS_DOT = 8
    ZS = 9
    ZS_DOT = 10


#: Output indices of the four Hall voltages h1..h4.
HALL_OUTPUTS: tuple[int, ...] = (Output.H1, Output.H2, Output.H3, Output.H4)

#: For each linear state index, the non-linear state index it comes from.
NL_TO_LINEAR: tuple[int, ...] = tuple(NLState[s.name] for s in State)

assert tuple(s.name.lower() for s in State) == STATE_NAMES
assert tuple(s.name.lower() for s in Input) == INPUT_NAMES
assert tuple(s.name.lower() for s in Output) == OUTPUT_NAMES
assert tuple(s.name.lower() for s in NLState) == NL_STATE_NAMES
