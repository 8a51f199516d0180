"""``relay``: the sim's ``publish_by_relay`` A/B, paired, in one running graph (:mod:`.paired`)."""

from .paired import run as _run


def run(options: dict | None = None) -> dict:
    """The observers' copies written by the relay process against in the tick
    (:func:`.paired.run`, on ``all_events_fifo_relay``)."""
    return _run(options, "relay")
