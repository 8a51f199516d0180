"""maglev_ros.deferred_log: a loop thread's log lines, written by a thread of their own."""
import threading

import pytest

from maglev_model.validation import ParameterError
from maglev_ros.deferred_log import DeferredLog


class Recorder:
    """A logger that notes each line, its severity and the thread that wrote it."""

    def __init__(self):
        self.lines = []

    def _note(self, level, text):
        self.lines.append((level, text, threading.current_thread().name))

    def debug(self, text):
        self._note("debug", text)

    def info(self, text):
        self._note("info", text)

    def warning(self, text):
        self._note("warning", text)

    def error(self, text):
        self._note("error", text)


def test_lines_are_written_in_order_with_their_severity_by_the_writer_thread():
    rec = Recorder()
    log = DeferredLog(rec, interval=0.01, name="writer")
    log.info("a")
    log.warning("b")
    log.error("c")
    log.debug("d")
    log.log("info", "e")
    assert not [line for line in rec.lines if line[2] == threading.current_thread().name]
    done = threading.Event()
    for _ in range(500):                 # the writer's own pass, not close()'s
        if len(rec.lines) == 5:
            done.set()
            break
        threading.Event().wait(0.01)
    log.close()
    assert done.is_set(), rec.lines
    assert rec.lines == [("info", "a", "writer"), ("warning", "b", "writer"), ("error", "c", "writer"),
                         ("debug", "d", "writer"), ("info", "e", "writer")]


def test_close_writes_what_is_queued_and_stops_the_writer():
    rec = Recorder()
    log = DeferredLog(rec, interval=60.0, name="writer")
    for k in range(3):
        log.info(f"line {k}")
    assert rec.lines == []                # the writer sleeps for a minute
    log.close()
    assert [t for _, t, _ in rec.lines] == ["line 0", "line 1", "line 2"]
    assert not log._thread.is_alive()
    log.close()                           # idempotent
    assert len(rec.lines) == 3


def test_a_bad_interval_is_named():
    with pytest.raises(ParameterError, match=r"^interval = 0"):
        DeferredLog(Recorder(), interval=0.0)


def test_an_unknown_level_is_named_and_nothing_is_queued():
    rec = Recorder()
    log = DeferredLog(rec, interval=60.0)
    with pytest.raises(ParameterError, match=r"^level = 'warn': expected one of 'debug', 'info', 'warning', 'error'"):
        log.log("warn", "x")
    log.close()
    assert rec.lines == []
