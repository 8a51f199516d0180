"""``compiled``: the estimator's and the controller's ``compiled`` A/B, paired, in one running
graph (:mod:`.paired`)."""

from .paired import run as _run


def run(options: dict | None = None) -> dict:
    """The observer's and the law's per-sample products as compiled calls, against numpy
    (:func:`.paired.run`, on ``all_events_fifo``; both nodes switched together)."""
    return _run(options, "compiled")
