"""maglev_bench.graphrun: the graphs the benches run are the graphs that ship."""

from dataclasses import replace

import pytest

from maglev_bench.graphrun import shipped, specs_for
from maglev_bringup import graph as G


@pytest.mark.parametrize("board", ["sim", "emulator"])
def test_only_the_processes_that_ship_at_real_time_priority_are_promoted(board):
    """The bench's promotion after lift-off catches the late threads of the control path
    and of the board emulator only. The recorder and the console run at normal priority
    as they ship, so the recorded keys measure the recorder as it ships (docs/performance.md,
    "The recorder at normal priority")."""
    cfg = replace(shipped("realtime", board, record=True, console=True), rt_priority=50)
    specs = specs_for(cfg, "/graphrun_test", G.repo_root())
    names = {s.name for s in specs}
    assert {"recorder", "console"} <= names
    expected = {"rig", "board_emulator"} if board == "emulator" else {"rig"}
    assert G.realtime_priorities(specs) == {name: 50 for name in expected}
    assert G.realtime_priorities(specs_for(replace(cfg, rt_priority=0), "/graphrun_test",
                                           G.repo_root())) == {}
