"""The simulated rig as a hardware interface of the control loop (pure).

:class:`SimulatedRig` offers :class:`maglev_sim.rig.Rig` to
:class:`maglev_model.loop.ControlLoop` the way ros2_control offers a
``SystemInterface`` to its controller manager: :meth:`~SimulatedRig.read`
gives the sample taken at the present tick ``t_k``, :meth:`~SimulatedRig.write`
takes the command answering it and advances the rig one period. The rig's
one-sample command latch makes the timing convention (docs/architecture.md):
the period ``[t_k, t_{k+1})`` runs with the command latched at ``t_k`` (the
answer to sample k-1), and the command written now acts over
``[t_{k+1}, t_{k+2})``.
"""

from __future__ import annotations

from typing import Any

__all__ = ["SimulatedRig"]


class SimulatedRig:
    """:class:`~maglev_sim.rig.Rig` as a hardware interface (``read``/``write``).

    Parameters
    ----------
    rig : maglev_sim.rig.Rig
        The simulated plant, sensors and actuators (the caller resets it).
    """

    __slots__ = ("rig",)

    def __init__(self, rig: Any) -> None:
        self.rig = rig

    def read(self, time: float, period: float) -> Any:
        """The sample at the present tick (:meth:`maglev_sim.rig.Rig.sample`).

        Parameters
        ----------
        time : float
            The host's time (s); the sample carries the rig's own ``t``.
        period : float
            Control period (s).

        Returns
        -------
        maglev_sim.rig.Sample
        """
        return self.rig.sample()

    def write(self, time: float, period: float, command: Any) -> None:
        """Advance the rig over ``[t_k, t_k + period)`` and latch ``command`` for the next
        period (:meth:`maglev_sim.rig.Rig.step`; ``None``: no answer in time, the last
        command is held and the next sample flagged late).

        Parameters
        ----------
        time : float
            The host's time (s).
        period : float
            Control period (s), > 0.
        command : maglev_model.signals.Command or None
        """
        self.rig.step(command, period)
