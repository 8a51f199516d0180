"""Fuzz the board-link parsers (bounded here; `python -m maglev_driver.fuzz` runs 1e5)."""
import random

from maglev_driver import fuzz
from maglev_driver import protocol as pr


def test_driver_parser_and_state_machine_survive_20000_datagrams():
    stats = fuzz.run(count=20_000, seed=7)
    # every kind of input was exercised and rejected for its own reason
    for key in ("valid", "mutated", "replay", "random", "command", "random_fields", "foreign"):
        assert stats.get(key, 0) > 500, key
    for reason in pr.REJECT_REASONS + ("foreign_source",):
        assert stats.get(f"rejected_{reason}", 0) > 0, reason
    assert stats["duplicates"] > 0 and stats["out_of_order"] > 0 and stats["stale"] > 0


def test_fuzz_main_exit_status():
    assert fuzz.main(["--count", "2000", "--seed", "1"]) == 0


def test_mutations_of_commands_never_escape_the_decoder():
    rng = random.Random(3)
    good = [pr.encode_command(fuzz.random_command(rng)) for _ in range(50)]
    for _ in range(5000):
        fuzz.check_decoders(fuzz.mutate(rng, rng.choice(good)))
