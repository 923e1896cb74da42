"""TimedChoice: one or two threads by measured time (synthetic times, no clocks)."""

import pytest

from warpmorph.solve import timed_choice
from warpmorph.solve.timed_choice import TimedChoice


def run(choice, cost, calls):
    """``calls`` picks, each recorded with ``cost[threads]`` seconds; the picks."""
    picks = []
    for _ in range(calls):
        threads = choice.pick()
        choice.record(threads, cost[threads])
        picks.append(threads)
    return picks


@pytest.mark.parametrize("slower", [1.5, 4.0, 8.0])
def test_both_sides_tried_first_then_the_faster_and_the_other_seldom_the_slower_it_is(slower):
    """The other side is tried every EXPLORE calls times how much slower it is
    (at most MAX_SPACING times): what trying costs stays below 1 / EXPLORE."""
    choice = TimedChoice()
    picks = run(choice, {1: slower, 2: 1.0}, 2000)
    first = timed_choice.FIRST_TRY
    assert picks[:first] == [2] * (first - 1) + [1]
    ones = [i + 1 for i, p in enumerate(picks) if p == 1]  # call numbers (from 1) that took one thread
    spacing = int(timed_choice.EXPLORE * min(slower, timed_choice.MAX_SPACING))
    assert ones == [first] + list(range(timed_choice.EXPLORE, 2001, spacing))
    extra = (len(ones) - 1) * (slower - 1.0) / 2000  # the time lost to trying, per call, against 1.0
    assert extra < 1.0 / timed_choice.EXPLORE
    assert choice.seconds == {1: slower, 2: 1.0}


def test_it_follows_a_change_of_load():
    """Two threads pay, then the second core gets busy: it moves to one thread
    within a few calls, and back when the core is free again."""
    choice = TimedChoice()
    run(choice, {1: 1.0, 2: 0.6}, 20)
    busy = run(choice, {1: 1.0, 2: 1.8}, 40)
    assert busy[-20:].count(1) >= 19
    free = run(choice, {1: 1.0, 2: 0.6}, 2 * timed_choice.EXPLORE * 2)  # within one spacing of 1.8x
    assert free[-20:].count(2) >= 19


def test_one_slow_call_does_not_flip_the_choice():
    choice = TimedChoice()
    run(choice, {1: 1.0, 2: 0.6}, 5)
    choice.record(2, 100.0)  # descheduled once: counted as CLIP times the mean at most
    assert choice.seconds[2] <= 0.6 + timed_choice.WEIGHT * (timed_choice.CLIP - 1) * 0.6 + 1e-12
    assert choice.pick() == 2


def test_seconds_are_per_unit_of_work():
    choice = TimedChoice()
    choice.record(2, 3.2, units=32)
    choice.record(1, 1.2, units=16)
    assert choice.seconds == {1: 0.075, 2: 0.1}
    assert [choice.pick() for _ in range(3)] == [1, 1, 1]  # both known: the faster


def test_timed_runs_the_picked_side_and_records_it():
    choice = TimedChoice()
    ran = []
    picks = [choice.timed(ran.append, units=4) for _ in range(timed_choice.FIRST_TRY)]
    assert ran == picks == [2] * (timed_choice.FIRST_TRY - 1) + [1]
    assert choice.seconds[1] is not None and choice.seconds[2] is not None


def test_a_fixed_side_is_always_picked():
    choice = TimedChoice()
    choice.fixed = 1
    assert run(choice, {1: 5.0, 2: 0.1}, 40) == [1] * 40


def test_the_first_samples_of_a_side_count_by_their_least():
    """A cold first call (fresh pages, cold caches) does not make two threads
    look slower than one: the first samples of a side count by their least."""
    choice = TimedChoice()
    cold = [5.0] + [1.0] * 100  # two threads: a slow first call, then 1.0
    picks = []
    for i in range(60):
        threads = choice.pick()
        choice.record(threads, cold[i] if threads == 2 else 1.5)
        picks.append(threads)
    assert choice.seconds[2] == 1.0
    assert picks[timed_choice.FIRST_TRY:].count(2) >= 58 - timed_choice.FIRST_TRY
