"""maglev_sim.answer_times: the board's view of each sample's answer, from given times (no clock)."""

import pytest

from maglev_sim.answer_times import SETTLE_SAMPLES, AnswerTimes

P = 1_000_000   # ns, 1 kHz


def _send(times, seq, wake_us=10, work_us=40):
    due = seq * P
    times.on_send(seq, due, due + wake_us * 1000, due + (wake_us + work_us) * 1000)
    return due + (wake_us + work_us) * 1000


def test_a_window_counts_on_time_late_and_lost_answers_as_the_board_sees_them():
    t = AnswerTimes(P)
    t.restart()
    n = 1000 + SETTLE_SAMPLES
    for seq in range(n):
        sent = _send(t, seq)
        if seq % 100 == 7:
            continue                                    # never answered: lost
        if seq % 100 == 9:
            t.on_answer(seq, seq * P + P + 1)           # after the next tick was due: late
        else:
            t.on_answer(seq, sent + 200_000)            # 0.2 ms after the send
            t.on_answer(seq, sent + 900_000)            # a second answer: the first counts
    w = t.window()
    assert w["first_seq"] == 0 and w["samples"] == 1000
    assert w["lost_samples"] == 10 and w["answered"] == 990 and w["on_time"] == 980
    assert w["on_time_fraction"] == pytest.approx(0.98)
    assert w["latency_p50_ms"] == pytest.approx(0.2)
    assert w["latency_max_ms"] == pytest.approx((P + 1 - 50_000) * 1e-6)
    assert w["wake_p50_us"] == pytest.approx(10.0) and w["work_p50_us"] == pytest.approx(40.0)


def test_the_next_window_starts_after_the_last_one_and_an_answer_to_an_unknown_sample_is_ignored():
    t = AnswerTimes(P, capacity=4096)
    for seq in range(500):
        t.on_answer(seq, _send(t, seq) + 100_000)
    t.on_answer(10_000, 1)                              # no such sample sent
    first = t.window()
    assert first["samples"] == 500 - SETTLE_SAMPLES and first["on_time_fraction"] == 1.0
    for seq in range(500, 700):
        _send(t, seq)                                   # none answered
    second = t.window()
    assert second["first_seq"] == 500 and second["samples"] == 700 - SETTLE_SAMPLES - 500
    assert second["lost_samples"] == second["samples"] and second["on_time_fraction"] == 0.0
    assert "latency_p50_ms" not in second
    assert t.window()["samples"] == 0                   # nothing new yet


def test_a_window_longer_than_the_ring_keeps_its_newest_samples():
    t = AnswerTimes(P, capacity=1024)
    for seq in range(5000):
        t.on_answer(seq, _send(t, seq) + 100_000)
    w = t.window()
    assert w["samples"] == 1024 - SETTLE_SAMPLES and w["first_seq"] == 5000 - 1024


def test_bad_construction_is_refused():
    with pytest.raises(ValueError, match="period_ns = 0"):
        AnswerTimes(0)
    with pytest.raises(ValueError, match=f"capacity = 10: expected period_ns > 0 and capacity > {SETTLE_SAMPLES}"):
        AnswerTimes(P, capacity=10)


def test_ticks_the_board_skipped_and_samples_it_sent_late_count_against_it():
    t = AnswerTimes(P)
    t.restart()
    n = 1000 + SETTLE_SAMPLES
    for seq in range(n):
        if seq % 100 in (3, 4):
            continue                                    # the board was late: ticks passed unsent
        if seq % 100 == 5:                              # sent 1.2 ms after its due time
            due = seq * P
            t.on_send(seq, due, due + 1_150_000, due + 1_200_000)
            t.on_answer(seq, due + 1_300_000)           # answered at once, still after the tick
            continue
        t.on_answer(seq, _send(t, seq) + 200_000)
    w = t.window()
    assert w["skipped_ticks"] == 20 and w["samples"] == 980
    assert w["sent_late"] == 10 and w["lost_sent_late"] == 0 and w["lost_samples"] == 0
    assert w["on_time"] == 970
    # over every tick of the window, the skipped ones included (as the timer floor counts)
    assert w["on_time_fraction"] == pytest.approx(970 / 1000)
