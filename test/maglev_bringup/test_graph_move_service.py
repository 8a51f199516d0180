"""``controller/move`` through the running lockstep graph (issue: conveyance).

Bad requests are refused with a reason that names the value and the limit,
and the slider stays put; a valid move executes and reports DONE on
``move_progress`` with the slider at its target.
"""

import math

import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]

#: (request distance_y, distance_z, max_speed, period) -> a word the reason must contain
BAD_MOVES = [
    ((math.nan, 0.0, 0.2, 0.0), "distance_y"),
    ((0.1, math.inf, 0.2, 0.0), "distance_z"),
    ((0.1, 0.0, 0.0, 0.0), "max_speed"),
    ((0.1, 0.0, -0.2, 0.0), "max_speed"),
    ((0.1, 0.0, 5.0, 0.0), "max_speed"),
    ((0.1, 0.0, math.nan, 0.0), "max_speed"),
    ((1.0, 0.0, 0.2, 0.0), "travel"),
    ((0.1, 0.0, 0.2, -0.4), "period"),
    ((0.1, 0.0, 0.2, 1.0e3), "period"),
    ((0.0, 0.0, 0.2, 0.0), "distance"),
]


@pytest.mark.timeout(900)
def test_move_service_refuses_bad_input_and_executes_a_valid_move(lockstep_session):
    _graph, client, ses = lockstep_session
    ses.connect(services=("set_mode", "move"))
    # not levitating yet: refused, with the reason
    r = client.move(0.05, 0.0, 0.2)
    assert r is not None and not r.accepted and "levitat" in r.reason.lower(), r
    t0 = ses.levitate(settle=0.5)
    before = client.truth()[-1, 2 + 7], client.truth()[-1, 2 + 9]
    for (dy, dz, v, period), word in BAD_MOVES:
        r = client.move(dy, dz, v, period)
        assert r is not None, "no answer from controller/move"
        assert not r.accepted, (dy, dz, v, period)
        assert word in r.reason, (word, r.reason)
    ses.wait_sim(ses.sim_time() + 0.5)
    gt = client.truth()
    after = gt[-1, 2 + 7], gt[-1, 2 + 9]
    # nothing moved: the slider is where it was (within the levitation controller's
    # own horizontal regulation, far below a refused move's distance)
    assert abs(after[0] - before[0]) < 0.5e-3 and abs(after[1] - before[1]) < 0.5e-3
    # a valid move: 100 mm at 200 mm/s, then DONE and the slider at the target
    start = after
    mv = ses.move(0.100, 0.200, settle=2.8)
    assert mv is not None and mv["accepted"]
    p = client.last_progress
    assert p is not None and int(p.state) == 1, (p.state, p.message)  # STATE_DONE
    gt = client.truth()
    travel = gt[-1, 2 + 7] - start[0]
    assert abs(travel - 0.100) < 0.1e-3, travel
    assert abs(gt[-1, 2 + 9] - start[1]) < 0.1e-3
    assert not gt[:, 16].any(), "pole face touched"
    assert t0 > 0.0

