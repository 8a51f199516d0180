"""One control loop for every host: read, update, write (pure, no rclpy).

The loop is shaped after ros2_control: a *hardware interface* (its
``SystemInterface``) gives the state of the rig by :meth:`read` and takes the
command by :meth:`write`; the *stages* (its chained controllers) turn the
sample into an estimate and the estimate into a command in :meth:`update`;
the *host* (the controller manager) owns the order and the clock and passes
the time and the period in::

    loop.read(time, period)     # hardware: the newest sample k, or None (nothing new)
    loop.update(time, period)   # estimator: Observer.update (SPEC 6.x, 9.x)
                                # controller: the levitation law + conveyor (SPEC 7, 8)
    loop.write(time, period)    # hardware: the command answering sample k

Every host drives this one loop: the offline run
(:func:`maglev_bringup.offline.run`, hardware :class:`maglev_sim.hardware.SimulatedRig`),
the composed real-time and lockstep hosts (the simulated rig, or the board link
:class:`maglev_driver.hardware.BoardLink`), and the tests. In a graph of
separate processes the estimator's and the controller's callbacks call the
same stages (:class:`ObserverStage`, :class:`ControllerStage`).

The timing convention (docs/architecture.md) is the hardware's: the command
written after sample k acts over ``[t_{k+1}, t_{k+2})`` (the simulated rig's
one-sample command latch, the board's next tick).

Protocols (duck-typed):

- hardware: ``read(time, period) -> sample | None`` and
  ``write(time, period, command) -> None``; a sample is the observer's
  ``SampleLike`` (``seq``, ``t`` (s), ``current`` (A), ``hall`` (4, V),
  ``slider_position`` (2, m), ``slider_velocity`` (2, m/s), ``coil_voltage``
  (V), ``slider_command`` (2, m/s), ``enabled``, ``flags``); a command has
  ``coil_voltage`` (V), ``slider_velocity`` (2, m/s), ``enable``.
- stage: ``update(time, period, input) -> output``.
"""

from __future__ import annotations

from typing import Any, Protocol

__all__ = ["ControlLoop", "ControllerStage", "Hardware", "ObserverStage", "Stage"]


class Hardware(Protocol):
    """A hardware interface (ros2_control's ``SystemInterface``: ``read``/``write``)."""

    def read(self, time: float, period: float) -> Any: ...

    def write(self, time: float, period: float, command: Any) -> None: ...


class Stage(Protocol):
    """One stage of the loop (ros2_control's controller ``update``)."""

    def update(self, time: float, period: float, value: Any) -> Any: ...


class ObserverStage:
    """The estimator's stage: :meth:`maglev_estimator.observer.Observer.update`.

    Parameters
    ----------
    observer : maglev_estimator.observer.Observer
        The Kalman observer (SPEC sections 6, 7, 9).
    """

    __slots__ = ("observer",)

    def __init__(self, observer: Any) -> None:
        self.observer = observer

    def update(self, time: float, period: float, sample: Any) -> Any:
        """The estimate ``x_k|k`` of sample ``k``.

        Parameters
        ----------
        time : float
            The host's time of the cycle (s); the observer times by ``sample.t``.
        period : float
            Control period (s), > 0.
        sample : SampleLike
            Sample ``k``.

        Returns
        -------
        maglev_estimator.observer.Estimate
        """
        return self.observer.update(period, sample)


class ControllerStage:
    """The controller's stage: :meth:`maglev_control.levitation.LevitationController.update`
    (the levitation law with the one-sample delay, the mode machine and the conveyor).

    Parameters
    ----------
    controller : maglev_control.levitation.LevitationController
    """

    __slots__ = ("controller",)

    def __init__(self, controller: Any) -> None:
        self.controller = controller

    def update(self, time: float, period: float, estimate: Any) -> Any:
        """The command answering the estimate's sample (``estimate.current``: the measured
        coil current, A).

        Returns
        -------
        maglev_model.signals.Command
            ``coil_voltage`` (V, absolute), ``slider_velocity`` ([uy, uz] m/s), ``enable``.
        """
        return self.controller.update(period, estimate, estimate.current)


class ControlLoop:
    """read -> update -> write over one hardware interface and the chained stages.

    Parameters
    ----------
    hardware : Hardware
        The rig's hardware interface.
    estimator : Stage
        sample -> estimate (e.g. :class:`ObserverStage`).
    controller : Stage
        estimate -> command (e.g. :class:`ControllerStage`).

    Attributes
    ----------
    sample, estimate, command
        What the last :meth:`read` and :meth:`update` gave (None before).
    cycles : int
        Cycles that ran (a :meth:`read` that gave a sample).
    """

    __slots__ = ("hardware", "estimator", "controller", "sample", "estimate", "command", "cycles")

    def __init__(self, hardware: Hardware, estimator: Stage, controller: Stage) -> None:
        self.hardware = hardware
        self.estimator = estimator
        self.controller = controller
        self.sample = None
        self.estimate = None
        self.command = None
        self.cycles = 0

    def read(self, time: float, period: float) -> Any:
        """The hardware's newest sample (None: nothing new, the cycle is skipped)."""
        self.sample = s = self.hardware.read(time, period)
        return s

    def update(self, time: float, period: float) -> Any:
        """The estimator's and the controller's stages on the last sample; returns the command."""
        self.estimate = est = self.estimator.update(time, period, self.sample)
        self.command = cmd = self.controller.update(time, period, est)
        self.cycles += 1
        return cmd

    def write(self, time: float, period: float) -> None:
        """The last command to the hardware."""
        self.hardware.write(time, period, self.command)

    def cycle(self, time: float, period: float) -> bool:
        """:meth:`read`, and when it gave a sample :meth:`update` and :meth:`write`;
        returns whether it did."""
        if self.read(time, period) is None:
            return False
        self.update(time, period)
        self.write(time, period)
        return True
