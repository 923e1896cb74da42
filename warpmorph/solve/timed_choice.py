"""One or two CPU threads for a task repeated many times, chosen by its measured wall time.

The two-thread CPU loops of a frame (the split solve, the split face loop, a
batch's two sets of frames) give the one-thread result bitwise; they only pay
while the second core is free. On a shared machine that changes from minute to
minute (bench/NOTES.md, issue 18: the face scan's solve on two threads took
0.72x of one thread's time at load 0.3 and 1.11x at load 2-2.8), so the choice
is not fixed at set-up: each task keeps a running mean of its wall time per
unit of work on each side, takes the faster, and tries the other side every
``EXPLORE``-th call, so it notices when the load changes.
"""

import time

#: Every this many calls the side not chosen is tried once (costs at most
#: 1 / EXPLORE of the difference while one side is clearly faster).
EXPLORE = 16
#: Weight of a new sample in the running mean.
WEIGHT = 0.25
#: A sample counts at most this many times the running mean (one descheduled
#: call on a busy machine must not flip the choice by itself).
CLIP = 3.0


class TimedChoice:
    """Between 1 and 2 threads, the one measured faster lately.

    Use: ``threads = choice.pick()``, run, ``choice.record(threads, seconds,
    units)``; or ``choice.timed(run)`` with ``run(threads)``. Safe to share
    between Python threads (a lost update only delays the choice a call).

    Attributes
    ----------
    seconds : dict {1: float or None, 2: float or None}, running mean wall
        seconds per unit of work of each side (None: not tried yet)
    """

    def __init__(self):
        self.seconds = {1: None, 2: None}
        self._calls = 0

    def pick(self):
        """The side to run now: an untried one first (two threads first), then
        the faster, the other every ``EXPLORE``-th call."""
        self._calls += 1
        one, two = self.seconds[1], self.seconds[2]
        if two is None:
            return 2
        if one is None:
            return 1
        best = 1 if one <= two else 2
        return 3 - best if self._calls % EXPLORE == 0 else best

    def record(self, threads, seconds, units=1):
        """Add a run of ``threads`` that took ``seconds`` for ``units`` of work."""
        sample = seconds / max(units, 1)
        mean = self.seconds[threads]
        if mean is None:
            self.seconds[threads] = sample
        else:
            self.seconds[threads] = mean + WEIGHT * (min(sample, CLIP * mean) - mean)

    def timed(self, run, units=1):
        """``run(threads)`` on the side ``pick`` gives, timed and recorded."""
        threads = self.pick()
        start = time.perf_counter()
        run(threads)
        self.record(threads, time.perf_counter() - start, units)
        return threads
