"""The benchmarks' process helper (maglev_bench.common.Proc)."""
import sys

from maglev_bench.common import Proc


def test_the_last_line_of_a_child_that_has_exited_is_found():
    """A child's last line, written just before it exits, is found after the exit (the
    reader thread may still be reading it when the child is reaped); a line never written
    is not."""
    for _ in range(20):
        proc = Proc([sys.executable, "-c", "print('{\"ticks\": 1}', flush=True)"])
        assert proc.wait(30.0) == 0
        assert proc.wait_for_line('"ticks"', 5.0)
        assert not proc.wait_for_line("never written", 0.5)
        proc.stop()
