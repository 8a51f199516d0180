"""``builtin_interfaces/Time`` stamps as seconds: the one conversion of every package."""


def stamp_seconds(stamp) -> float:
    """Seconds of a stamp (``sec + 1e-9 nanosec``; a message's ``header.stamp``, also a
    deserialized bag message's)."""
    return stamp.sec + 1e-9 * stamp.nanosec


class Stamped:
    """A message (or a core's object) seen through a core's protocol at the time of a stamp.

    Every attribute is the wrapped object's, except ``t``: the stamp's time (s). The
    one adapter between the messages and the cores: a ``raw_sample`` as the observer's
    ``SampleLike``, a ``state_estimate`` as the controller's estimate, a rig's or a
    board's sample stamped by its host.

    Parameters
    ----------
    inner : object
        The message or core object (its fields are read, never copied).
    t : float
        Time of its stamp (s).
    """

    __slots__ = ("_inner", "t")

    def __init__(self, inner, t: float) -> None:
        self._inner = inner
        self.t = t

    @classmethod
    def message(cls, msg) -> "Stamped":
        """``msg`` at its ``header.stamp``."""
        return cls(msg, stamp_seconds(msg.header.stamp))

    def __getattr__(self, name: str):
        return getattr(self._inner, name)
