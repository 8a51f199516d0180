"""``builtin_interfaces/Time`` stamps as seconds: the one conversion of every package."""


def stamp_seconds(stamp) -> float:
    """Seconds of a stamp (``sec + 1e-9 nanosec``; a message's ``header.stamp``, also a
    deserialized bag message's)."""
    return stamp.sec + 1e-9 * stamp.nanosec
