"""Interleaved medians for side-by-side timings on a shared machine."""

import time

import numpy as np


def interleaved_medians(fns, repeats, clock=time.perf_counter, warm_up=False, rotate=False):
    """Median seconds of each callable, all run in turn ``repeats`` times, so
    that load on the machine hits all alike.

    Parameters
    ----------
    fns : dict of name -> callable
    repeats : int
    clock : ``time.perf_counter`` (wall) or ``time.thread_time`` (this
        thread's CPU time: being descheduled does not count)
    warm_up : bool, run each once first
    rotate : bool, start each round one callable later, so that none always
        follows the same one (what ran before leaves the caches, and the CPU
        helper thread, as it left them: a horse frame right after a
        one-thread frame and CHOLMOD's solve took 0.05-0.1 ms more than the
        same frame later in the round, bench/NOTES.md, fourth session)

    Returns
    -------
    dict of name -> float seconds
    """
    if warm_up:
        for fn in fns.values():
            fn()
    runs = {name: [] for name in fns}
    names = list(fns)
    for r in range(repeats):
        shift = r % len(names) if rotate and names else 0
        for name in names[shift:] + names[:shift]:
            fn = fns[name]
            start = clock()
            fn()
            runs[name].append(clock() - start)
    return {name: float(np.median(r)) for name, r in runs.items()}


def interleaved_thread_medians(fns, repeats):
    """Median thread CPU seconds of each callable, run in turn ``repeats`` times after one warm-up."""
    return interleaved_medians(fns, repeats, clock=time.thread_time, warm_up=True)
