"""``slack``: the sim's ``publish_in_slack`` A/B, paired, in one running graph (:mod:`.paired`)."""

from .paired import run as _run


def run(options: dict | None = None) -> dict:
    """The observers' copies in the period's slack against in the tick (:func:`.paired.run`)."""
    return _run(options, "slack")
