"""Interleaved medians for side-by-side timings on a shared machine."""

import time

import numpy as np


def interleaved_medians(fns, repeats, clock=time.perf_counter, warm_up=False):
    """Median seconds of each callable, all run in turn ``repeats`` times, so
    that load on the machine hits all alike.

    Parameters
    ----------
    fns : dict of name -> callable
    repeats : int
    clock : ``time.perf_counter`` (wall) or ``time.thread_time`` (this
        thread's CPU time: being descheduled does not count)
    warm_up : bool, run each once first

    Returns
    -------
    dict of name -> float seconds
    """
    if warm_up:
        for fn in fns.values():
            fn()
    runs = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            start = clock()
            fn()
            runs[name].append(clock() - start)
    return {name: float(np.median(r)) for name, r in runs.items()}


def interleaved_thread_medians(fns, repeats):
    """Median thread CPU seconds of each callable, run in turn ``repeats`` times after one warm-up."""
    return interleaved_medians(fns, repeats, clock=time.thread_time, warm_up=True)
