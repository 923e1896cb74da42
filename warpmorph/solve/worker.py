"""One helper thread per process for the CPU kernels' two-thread loops.

A split face loop or solve hands its second half to this thread instead of
starting a POSIX thread per phase (``kernels/native_threads.py``,
``ON_TWO_THREADS_WORKER``): pthread_create and join cost 10-56 us a phase on
this project's 2-core VM, as much as the horse's whole split would save. The
thread is a daemon Python thread whose one Warp launch (``worker_loop_kernel``,
which releases the GIL) runs the posted jobs; after each job it spins about
``SPIN`` pause instructions for the next phase of the frame, then sleeps on a
futex. A job it has not taken when the caller's own half is done is taken
back by the caller, so a busy second core costs about nothing.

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

#: futex's system call number by machine (Linux)
FUTEX = {"x86_64": 202, "amd64": 202, "aarch64": 98, "arm64": 98}
#: Pause instructions the helper spins after a job before it sleeps: about
#: 110 us on this project's Xeon (11 ns a pause, measured), more than the
#: gap between the phases of one frame.
SPIN = 10000
#: Seconds ``address()`` waits at most for a new helper's loop to run (it
#: needs the GIL once, to enter its launch), and ``stop()`` between wakes.
START_WAIT = 5.0
STOP_WAKE = 0.05
#: int32 slots of the control block (kernels/native_threads.py, WorkerControl)
_STATE, _SEQ, _SLEEPING, _STOP, _ALIVE, _OWNER, _SPIN, _FUTEX = range(8)
#: int64 slots
_SERVED, _TAKEN_BACK, _JOB, _ARG, _SYSCALL, _YIELD = range(4, 10)
_WAKE = 1 | 128  # FUTEX_WAKE | FUTEX_PRIVATE_FLAG

_lock = threading.Lock()
_control = np.zeros(16, dtype=np.int64)  # never freed: recorded launches hold its address
_thread = None
_held = []  # the loop's launch and module: its code must stay loaded while the thread runs


def _libc():
    try:
        libc = ctypes.CDLL(None)
        return libc, ctypes.cast(libc.syscall, ctypes.c_void_p).value, ctypes.cast(libc.sched_yield,
                                                                                 ctypes.c_void_p).value
    except (OSError, AttributeError):
        return None, 0, 0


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
    words[_FUTEX] = FUTEX[platform.machine().lower()]
    _control[_SYSCALL], _control[_YIELD] = syscall, sched_yield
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
