"""``fastlane``: the sim's ``fast_lane`` A/B, paired, in one running graph (:mod:`.paired`)."""

from .paired import run as _run


def run(options: dict | None = None) -> dict:
    """The chain by calls on the cores' objects, messages built after the command, against
    the chain through the messages (:func:`.paired.run`, on ``all_events_fifo``)."""
    return _run(options, "fastlane")
