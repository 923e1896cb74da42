"""One or two CPU threads for a task repeated many times, chosen by its measured wall time.

The two-thread CPU loops of a frame (the split solve, the split face loop, a
batch's two sets of frames) give the one-thread result bitwise; they only pay
while the second core is free. On a shared machine that changes from minute to
minute (bench/NOTES.md, issue 18: the face scan's solve on two threads took
0.72x of one thread's time at load 0.3 and 1.11x at load 2-2.8), so the choice
is not fixed at set-up: each task keeps a running mean of its wall time per
unit of work on each side, takes the faster, and tries the other side once
in a while (``EXPLORE``), so it notices when the load changes.
"""

import time

#: The side not chosen is tried once every EXPLORE calls, times how much
#: slower it was (at most ``MAX_SPACING`` times): so trying costs less than
#: 1 / EXPLORE of the time while that side is at most MAX_SPACING times slower
#: (the horse's split solve took 2.5x, and 7x, one thread's time at load 1.7).
#: A try that beats the chosen side's mean by ``BEAT`` is taken at its word:
#: the choice turns at once, and the next calls measure it (a margin, so one
#: lucky call on a busy machine does not turn it: face scan, other core busy,
#: 5.32-5.39 ms a frame against 5.49-5.63 without it).
EXPLORE = 32
MAX_SPACING = 8.0
BEAT = 0.8
#: One thread is first tried at this call (two threads before it); a side's
#: mean is the least of its first samples below this count (the first call of
#: a batch or a frame also pays for cold caches and fresh pages), a running
#: mean after.
FIRST_TRY = 4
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
    fixed : None, 1 or 2: set, ``pick`` always gives it (for measurements)
    """

    def __init__(self):
        self.seconds = {1: None, 2: None}
        self.fixed = None
        self._calls = 0
        self._samples = {1: 0, 2: 0}
        self._next_try = EXPLORE

    def pick(self):
        """The side to run now: two threads first, one thread at call
        ``FIRST_TRY``, then the faster, the other once in a while (``EXPLORE``;
        ``fixed`` if set)."""
        if self.fixed is not None:
            return self.fixed
        self._calls += 1
        one, two = self.seconds[1], self.seconds[2]
        if two is None:
            return 2
        if one is None:
            return 1 if self._calls >= FIRST_TRY else 2
        best = self.best()
        if self._calls < self._next_try:
            return best
        slower = max(one, two) / max(min(one, two), 1e-300)
        self._next_try = self._calls + int(EXPLORE * min(slower, MAX_SPACING))
        return 3 - best

    def best(self):
        """The side it takes now, without counting a call: ``fixed`` if set,
        else the faster of the two measured sides (None until both are)."""
        if self.fixed is not None:
            return self.fixed
        one, two = self.seconds[1], self.seconds[2]
        if one is None or two is None:
            return None
        return 1 if one <= two else 2

    def record(self, threads, seconds, units=1):
        """Add a run of ``threads`` that took ``seconds`` for ``units`` of work."""
        sample = seconds / max(units, 1)
        mean, other = self.seconds[threads], self.seconds[3 - threads]
        self._samples[threads] += 1
        if mean is None or (other is not None and other < mean and sample < BEAT * other):
            self.seconds[threads] = sample  # a try of the slower side beat the faster clearly: take it at its word
        elif self._samples[threads] < FIRST_TRY:
            self.seconds[threads] = min(mean, sample)  # the first calls also pay for cold caches and fresh pages
        else:
            self.seconds[threads] = mean + WEIGHT * (min(sample, CLIP * mean) - mean)

    def timed(self, run, units=1):
        """``run(threads)`` on the side ``pick`` gives, timed and recorded."""
        threads = self.pick()
        start = time.perf_counter()
        run(threads)
        self.record(threads, time.perf_counter() - start, units)
        return threads
