"""One helper thread per process for the CPU kernels' two-thread loops.

A split face loop or solve hands its second half to this thread instead of
starting a POSIX thread per phase (``kernels/native_threads.py``,
``ON_TWO_THREADS_WORKER``): pthread_create and join cost 10-56 us a phase on
this project's 2-core VM, as much as the horse's whole split would save. The
thread is a daemon Python thread whose one Warp launch (``worker_loop_kernel``,
which releases the GIL) runs the posted jobs; after each job it spins about
``SPIN`` pause instructions for the next phase of the frame, then
``YIELD_SPIN`` more, yielding its CPU every 256, for the next frame, then
sleeps on a futex. A job it has not taken when the caller's own half is done
is taken back by the caller, so a busy second core costs about nothing. A
caller that finds the helper last seen on its own CPU (where this VM's
scheduler often woke it) first moves it to the process's other CPUs
(``moves()`` counts it); the helper stops spinning when it finds itself on
the CPU the last caller posted from.

Started on the first call of ``address()``, by a launch that may use two
threads; stopped by ``stop()``, which also runs at interpreter exit. In a
process forked from one with a helper, the helper is not running (the kernels
fall back to a thread per phase) until ``address()`` is next called. Linux on
x86-64 and aarch64 only (the futex call's number); elsewhere ``address()`` is 0.
"""

import atexit
import ctypes
import os
import platform
import threading
import time

import numpy as np
import warp as wp

from ..kernels import native_threads

#: futex's, sched_setaffinity's and gettid's system call numbers by machine (Linux)
FUTEX = {"x86_64": 202, "amd64": 202, "aarch64": 98, "arm64": 98}
SET_AFFINITY = {"x86_64": 203, "amd64": 203, "aarch64": 122, "arm64": 122}
GETTID = {"x86_64": 186, "amd64": 186, "aarch64": 178, "arm64": 178}
#: Pause instructions the helper spins after a job before it sleeps: about
#: 110 us on this project's Xeon (11 ns a pause, measured), more than the
#: gap between the phases of one frame.
SPIN = 10000
#: Pauses it spins after those, yielding the CPU every 256 (to anything else
#: runnable there), before it sleeps: waking a sleeping helper cost a frame
#: 40-60 us here (bench/NOTES.md, fourth session).
YIELD_SPIN = 200_000
#: Seconds ``address()`` waits at most for a new helper's loop to run (it
#: needs the GIL once, to enter its launch), and ``stop()`` between wakes.
START_WAIT = 5.0
STOP_WAKE = 0.05
#: int32 slots of the control block (kernels/native_threads.py, WorkerControl)
_STATE, _SEQ, _SLEEPING, _STOP, _ALIVE, _OWNER, _SPIN, _FUTEX = range(8)
#: int64 slots
_SERVED, _TAKEN_BACK, _JOB, _ARG, _SYSCALL, _YIELD, _GETCPU, _TID = range(4, 12)
_MOVES, _ALLOWED = 14, 16
#: int32 slots within int64 slots 12, 13 and 15 (14 is moves)
_HELPER_CPU, _CALLER_CPU, _AFFINITY_NR, _GETTID_NR = range(24, 28)
_MASK_WORDS, _YIELD_SPIN = 30, 31
_WAKE = 1 | 128  # FUTEX_WAKE | FUTEX_PRIVATE_FLAG

_lock = threading.Lock()
_control = np.zeros(32, dtype=np.int64)  # never freed: recorded launches hold its address
_thread = None
_held = []  # the loop's launch and module: its code must stay loaded while the thread runs


def _libc():
    try:
        libc = ctypes.CDLL(None)
        return libc, ctypes.cast(libc.syscall, ctypes.c_void_p).value, ctypes.cast(libc.sched_yield,
                                                                                 ctypes.c_void_p).value
    except (OSError, AttributeError):
        return None, 0, 0


def _getcpu_address():
    """The address of libc's ``sched_getcpu`` (0 if it has none)."""
    try:
        return ctypes.cast(ctypes.CDLL(None).sched_getcpu, ctypes.c_void_p).value or 0
    except (OSError, AttributeError):
        return 0


def _allowed_mask():
    """The CPUs this process may use as 64-bit words (at most 16: CPUs 0-1023), or [] if unknown."""
    cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else set()
    if not cpus or max(cpus) >= 1024:
        return []
    words = [0] * (max(cpus) // 64 + 1)
    for cpu in cpus:
        words[cpu // 64] |= 1 << (cpu % 64)
    return words


def supported():
    """Whether this platform can run the helper (Linux, x86-64 or aarch64)."""
    return platform.system() == "Linux" and platform.machine().lower() in FUTEX and _libc()[1] != 0


def address():
    """The address of the helper's control block for the kernels' ``worker``
    argument, starting the helper if it is not running; 0 where it cannot run."""
    thread = _thread  # read once: stop() may clear it meanwhile
    if thread is not None and thread.is_alive():
        return _control.ctypes.data
    if not supported():
        return 0
    with _lock:
        if _thread is None or not _thread.is_alive():
            try:
                _start()
            except RuntimeError:  # no thread can start (interpreter shutdown, thread limits): a thread per phase
                return 0
    return _control.ctypes.data


def _start():
    global _thread
    _, syscall, sched_yield = _libc()
    words = _control[:4].view(np.int32)
    # state and owner are left as they are: a caller that posted its half as
    # the last helper stopped still holds them, and takes its job back or
    # finds it run by this helper (zeros in a new process and in a fork's child)
    words[_STOP] = 0
    words[_SPIN] = SPIN
    machine = platform.machine().lower()
    words[_FUTEX] = FUTEX[machine]
    _control[_SYSCALL], _control[_YIELD] = syscall, sched_yield
    # where the helper and its callers run: a caller moves the helper off its own CPU (kernels/native_threads.py)
    mask = _allowed_mask()
    halves = _control.view(np.int32)
    halves[_HELPER_CPU] = halves[_CALLER_CPU] = -1
    halves[_AFFINITY_NR], halves[_GETTID_NR] = SET_AFFINITY[machine], GETTID[machine]
    _control[_TID] = 0
    halves[_MASK_WORDS], halves[_YIELD_SPIN] = len(mask), YIELD_SPIN
    _control[_ALLOWED:_ALLOWED + len(mask)] = np.array(mask, dtype=np.uint64).view(np.int64)
    _control[_GETCPU] = _getcpu_address() if len(mask) > 1 or (mask and bin(mask[0]).count("1") > 1) else 0
    cpu = wp.get_device("cpu")
    kernel = native_threads.worker_loop_kernel
    launch = wp.launch(kernel, dim=1, inputs=[wp.uint64(_control.ctypes.data)], device=cpu, record_cmd=True)
    _held[:] = [launch, kernel.module.load(cpu)]  # compiled and loaded here, not on the helper's thread
    _thread = threading.Thread(target=launch.launch, name="warpmorph-helper", daemon=True)
    _thread.start()
    deadline = time.monotonic() + START_WAIT  # running once address() returns: the next split uses it
    while words[_ALIVE] != 1 and _thread.is_alive() and time.monotonic() < deadline:
        time.sleep(1e-4)


def running():
    """Whether the helper's loop is running now."""
    thread = _thread
    return thread is not None and thread.is_alive() and int(_control[:4].view(np.int32)[_ALIVE]) == 1


def served():
    """Jobs the helpers of this process have run, and jobs their callers took
    back. Every split phase handed to a helper counts in one of them."""
    return int(_control[_SERVED]), int(_control[_TAKEN_BACK])


def moves():
    """Times a caller found the helper on its own CPU and moved it to another."""
    return int(_control[_MOVES])


def stop():
    """Stop the helper and wait for its thread (a later ``address()`` starts a
    new one). Frames computed meanwhile start a thread per phase."""
    global _thread
    with _lock:
        thread = _thread
        if thread is None:
            return
        words = _control[:4].view(np.int32)
        words[_STOP] = 1
        libc = _libc()[0]
        while thread.is_alive():  # woken again until it ends: these plain stores are not ordered for its loads
            words[_SEQ] += 1
            libc.syscall(ctypes.c_long(words[_FUTEX]), ctypes.c_void_p(_control.ctypes.data + 4 * _SEQ),
                         ctypes.c_long(_WAKE), ctypes.c_long(1), None, None, ctypes.c_long(0))
            thread.join(STOP_WAKE)
        _thread = None
        words[_STOP] = 0


def _after_fork_in_child():
    """The helper's thread is not in the child: mark it stopped (kernels then
    start a thread per phase) until ``address()`` starts one."""
    global _thread, _lock
    _thread = None
    _lock = threading.Lock()  # another thread of the parent may have held it (in stop() or a start)
    _control[:4] = 0  # alive, owner, state 0


atexit.register(stop)
if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)
