"""A reference truth-state feedback for tests and benchmarks of the simulator (pure).

Not the project's controller (that is ``maglev_control``): a discrete LQR on
the *true* state with the architecture's one-sample delay, so that the engine
can be exercised in closed loop (a levitated ball is open-loop unstable) by
code that must not depend on the estimator or the controller.

Design: ``(A_p, B_p)`` of (2.39) discretised (zero-order hold) at ``dt``,
augmented with the one-sample input delay
(:func:`maglev_model.linear.augment_input_delay`), discrete LQR
(:func:`maglev_model.synthesis.lqr_discrete`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from maglev_model import linear, synthesis
from maglev_model.dynamics import to_linear_state
from maglev_model.params import ModelParams

try:
    from maglev_model.signals import Command
except ImportError:  # maglev_model without Command yet: same fields
    class Command(NamedTuple):  # type: ignore[no-redef]
        """Actuator command: absolute coil voltage (V), slider velocities (m/s), enable."""

        coil_voltage: float
        slider_velocity: tuple
        enable: bool

__all__ = ["Command", "TruthStateFeedback"]

#: State weights of the augmented state [xp (9), applied input (3)].
DEFAULT_Q = (1.0e6, 50.0, 50.0, 50.0, 50.0, 50.0, 100.0, 200.0, 200.0, 0.0, 0.0, 0.0)
#: Input weights [e, uy, uz].
DEFAULT_R = (1.0, 200.0, 200.0)


class TruthStateFeedback:
    """``c_k = u_eq - K [xp_k - xp_ref; applied_k - u_ref]`` from the true state.

    Parameters
    ----------
    params : ModelParams
    dt : control period (s)
    q, r : diagonal LQR weights of the augmented state and of the input.
    horizontal : False: zero the horizontal gains (slider commands only
        from the reference; the ball swings freely).
    """

    def __init__(self, params: ModelParams, dt: float, q=DEFAULT_Q, r=DEFAULT_R,
                 horizontal: bool = True):
        self.params = params
        self.dt = dt
        Ad, Bd = linear.discretize_matrices(linear.state_matrix(params), linear.input_matrix(params), dt)
        Aa, Ba = linear.augment_input_delay(Ad, Bd, 1)
        self.K = synthesis.lqr_discrete(Aa, Ba, np.diag(q), np.diag(r))[0]
        if not horizontal:
            self.K[1:, :] = 0.0
        self.Aa, self.Ba = Aa, Ba

    def command(self, state, applied, slider=(0.0, 0.0), x_ref: float = 0.0) -> Command:
        """The command answering a sample whose true 11-state is ``state``.

        ``applied``: ``[coil_voltage, uy, uz]`` applied over the sample's period
        (absolute V, m/s), as the sample reports it; ``slider``: slider velocity
        references (m/s); ``x_ref``: vertical reference (m).
        """
        p = self.params.plant
        i_ref = np.sqrt(p.m * p.g / p.k) * (p.X + x_ref)
        u_ref = np.array([p.R * i_ref - p.E1, slider[0], slider[1]])
        z_ref = np.zeros(12)
        z_ref[0] = x_ref
        z_ref[6] = i_ref - p.I_eq
        z_ref[7:9] = slider
        z_ref[9:] = u_ref
        z = np.empty(12)
        z[:9] = to_linear_state(state, self.params)
        z[9] = applied[0] - p.E1
        z[10:] = applied[1:3]
        u = u_ref - self.K @ (z - z_ref)
        return Command(p.E1 + float(u[0]), (float(u[1]), float(u[2])), True)

    def for_rig(self, rig, slider=(0.0, 0.0), x_ref: float = 0.0) -> Command:
        """:meth:`command` for the rig's present tick (true state, reported applied input)."""
        smp = rig.sample()
        applied = (smp.coil_voltage, smp.slider_command[0], smp.slider_command[1])
        return self.command(rig.state, applied, slider, x_ref)
