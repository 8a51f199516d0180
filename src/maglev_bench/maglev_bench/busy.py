"""A busy loop, a process of its own (``python -m maglev_bench.busy``): one core's load at
normal priority for ``bench realtime --stress`` (:class:`.common.Stress`); ends on SIGINT/SIGTERM."""

import signal
import sys


def main() -> int:
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        while True:
            pass
    except KeyboardInterrupt:
        return 0


if __name__ == "__main__":
    sys.exit(main())
