"""The read lane: concurrent reads of one past share one computation, and a full lane
refuses at once with a 503 rather than queueing behind the reads it already runs."""

import asyncio
import threading

import pytest

from priorstore.reads.read_lane import LaneFull, ReadLane


def test_concurrent_reads_of_one_key_share_one_computation_and_take_one_place() -> None:
    lane = ReadLane(total=1, per_domain=1)
    calls = []
    release = threading.Event()

    def work() -> str:
        calls.append(1)
        release.wait(5)
        return "counts"

    async def scenario() -> list[str]:
        readers = [asyncio.create_task(lane.run("grid", ("past", "v7"), work)) for _ in range(8)]
        await asyncio.sleep(0.05)
        assert lane.running == 1  # the followers wait without a place of their own
        release.set()
        return await asyncio.gather(*readers)

    assert asyncio.run(scenario()) == ["counts"] * 8
    assert len(calls) == 1
    assert lane.running == 0


def test_a_full_lane_refuses_with_a_503_and_a_domain_cannot_take_all_of_it() -> None:
    lane = ReadLane(total=3, per_domain=2)
    release = threading.Event()

    async def scenario() -> None:
        held = [asyncio.create_task(lane.run("a", ("past", i), lambda: release.wait(5))) for i in range(2)]
        await asyncio.sleep(0.05)
        with pytest.raises(LaneFull) as refused:
            await lane.run("a", ("past", 2), lambda: True)
        assert refused.value.status_code == 503
        assert refused.value.details["limit_per_domain"] == 2
        other = asyncio.create_task(lane.run("b", ("past", 3), lambda: release.wait(5)))
        await asyncio.sleep(0.05)
        with pytest.raises(LaneFull):
            await lane.run("c", ("past", 4), lambda: True)
        release.set()
        await asyncio.gather(*held, other)
        assert await lane.run("c", ("past", 4), lambda: "free again") == "free again"

    asyncio.run(scenario())


def test_a_failed_computation_fails_every_reader_that_shared_it() -> None:
    lane = ReadLane(total=1, per_domain=1)
    release = threading.Event()

    def work() -> None:
        release.wait(5)
        raise LookupError("no such domain")

    async def scenario() -> list[object]:
        readers = [asyncio.create_task(lane.run("grid", "k", work)) for _ in range(3)]
        await asyncio.sleep(0.05)
        release.set()
        return await asyncio.gather(*readers, return_exceptions=True)

    assert [type(result) for result in asyncio.run(scenario())] == [LookupError] * 3
    assert lane.running == 0
