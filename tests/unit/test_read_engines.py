"""The replicas' turn: reads spread over the replicas that are up, and one that failed comes
back after `down_seconds` (the routing itself runs against a real standby in
tests/system/test_read_replicas.py)."""

import time

from sqlalchemy import create_engine

from priorstore.store.replicas import ReadEngines, replica_engine


def test_reads_take_the_replicas_in_turn_and_skip_one_marked_down_for_a_while():
    primary = create_engine("postgresql+psycopg://p@primary/priors")  # engines connect lazily
    first, second = (replica_engine(f"postgresql+psycopg://r@replica-{i}/priors") for i in (1, 2))
    engines = ReadEngines(primary, [first, second], down_seconds=0.2)
    assert [engines.in_turn()[0] for _ in range(4)] == [first, second, first, second]
    engines.mark_down(first)
    assert [engines.in_turn() for _ in range(3)] == [[second]] * 3
    time.sleep(0.25)
    assert sorted(map(id, engines.in_turn())) == sorted(map(id, [first, second]))
    assert ReadEngines(primary, [], down_seconds=1).in_turn() == []
