"""The telemetry hand-over is bounded in bytes: a stalled consumer costs at most the budget, and says so."""

from __future__ import annotations

import time
import tracemalloc

import pytest
from tests.webapp_helpers import wait_until

from app.web.handover import BoundedQueue
from app.web.live_loop import Event, LiveLoop, Sample, item_bytes
from app.world.robots import get_scenario
from app.world.session import Session
from app.web.ui import status_markdown


def test_queue_drops_the_oldest_beyond_its_budget_and_counts_them() -> None:
    queue = BoundedQueue(100, size=lambda item: 30)
    for i in range(5):
        queue.put(i)
    assert queue.nbytes == 90 and queue.dropped == 2
    assert list(queue.take_all()) == [2, 3, 4]  # the newest kept, in order
    assert len(queue) == 0 and queue.nbytes == 0
    queue.put(5)
    assert list(queue.take_all()) == [5] and queue.dropped == 2
    with pytest.raises(ValueError):
        BoundedQueue(0, size=len)


def test_a_sample_costs_what_item_bytes_says() -> None:
    """The byte estimate against the memory tracemalloc sees 2,000 real samples take."""
    session = Session(get_scenario("paper"))
    session.tick()
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        samples = [Sample(0.0, session.tick(), 0.03) for _ in range(2000)]
        measured = (tracemalloc.get_traced_memory()[0] - before) / len(samples)
    finally:
        tracemalloc.stop()
    assert 0.8 * measured < item_bytes(samples[0]) < 1.25 * measured, (item_bytes(samples[0]), measured)
    assert item_bytes(Event(0.0, "x" * 100)) > 100


def test_a_stalled_consumer_keeps_the_loop_within_budget_and_the_status_says_so() -> None:
    budget = 2**20  # ~160 samples: nobody drains this loop's queue
    loop = LiveLoop(Session(get_scenario("paper")), queue_bytes=budget)
    loop.start()
    try:
        wait_until(lambda: loop.stats().telemetry_dropped > 500, timeout=20, what="drops from the full queue")
        time.sleep(0.2)
        assert loop.telemetry.nbytes <= budget and loop.running
        stats = loop.stats()
        assert stats.telemetry_dropped + len(loop.telemetry) >= stats.ticks  # each tick queued or counted
    finally:
        loop.stop()
    assert f"telemetry dropped {stats.telemetry_dropped}" in status_markdown(None, stats, "proposed", 0.03, False)
    newest = loop.telemetry.take_all()[-1]
    assert isinstance(newest, Sample) and newest.t > 0.3  # the oldest went, not the newest
