"""TimedChoice: one or two threads by measured time (synthetic times, no clocks)."""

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


def test_both_sides_tried_first_then_the_faster_with_one_try_of_the_other_every_explore_calls():
    choice = TimedChoice()
    picks = run(choice, {1: 1.0, 2: 0.6}, 4 * timed_choice.EXPLORE)
    assert picks[:2] == [2, 1]
    ones = [i + 1 for i, p in enumerate(picks) if p == 1]  # call numbers (from 1) that took one thread
    assert ones == [2] + [n * timed_choice.EXPLORE for n in range(1, 5)]
    assert choice.seconds == {1: 1.0, 2: 0.6}


def test_it_follows_a_change_of_load():
    """Two threads pay, then the second core gets busy: it moves to one thread
    within a few calls, and back when the core is free again."""
    choice = TimedChoice()
    run(choice, {1: 1.0, 2: 0.6}, 20)
    busy = run(choice, {1: 1.0, 2: 1.8}, 40)
    assert busy[-20:].count(1) >= 19
    free = run(choice, {1: 1.0, 2: 0.6}, 60)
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
    assert [choice.pick() for _ in range(3)] == [1, 1, 1]


def test_timed_runs_the_picked_side_and_records_it():
    choice = TimedChoice()
    ran = []
    assert choice.timed(ran.append) == 2
    assert choice.timed(ran.append, units=4) == 1
    assert ran == [2, 1]
    assert choice.seconds[1] is not None and choice.seconds[2] is not None
