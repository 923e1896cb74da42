"""How the ``warpmorph`` command stops: signals become exceptions, a closed stdout ends it quietly.

SIGINT (Ctrl-C) raises KeyboardInterrupt and SIGTERM / SIGHUP raise
:class:`Stopped`, so that ``finally`` blocks and the atomic file writers clean
up on the way out; the command then exits with 128 + the signal number. A
write to a stdout whose reader has gone raises :class:`StdoutClosed` instead
of an OSError, and the command exits with :data:`EXIT_PIPE_CLOSED`, silently.
"""

import os
import signal
import sys
import threading

#: The signals that stop the command (those the platform has).
STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")
#: Exit status when stdout is closed early: 128 + SIGPIPE, as if SIGPIPE had ended the process.
EXIT_PIPE_CLOSED = 128 + 13


class Stopped(BaseException):
    """SIGTERM or SIGHUP asked the command to stop (SIGINT raises KeyboardInterrupt).

    A BaseException, like KeyboardInterrupt, so that ``except Exception`` in
    a library lets it through while ``finally`` blocks and the atomic writers
    still clean up.

    Attributes
    ----------
    signum : int, the signal
    """

    def __init__(self, signum):
        super().__init__(signum)
        self.signum = signum


class StdoutClosed(Exception):
    """The reader of stdout went away (a closed pipe)."""


class StopSignals:
    """Turn SIGINT, SIGTERM and SIGHUP into exceptions inside a ``with`` block.

    Each signal is also remembered in ``received``, because some libraries
    swallow the exception (trimesh's optional imports catch BaseException):
    :meth:`check` raises it again. A signal that was ignored when the block
    started (``nohup``, a background job) stays ignored. Outside the main
    thread nothing is installed. The previous handlers come back at the end,
    unless a stop arrived: then the command is ending, and the stop signals
    stay ignored, so that a burst of them (2 to 5 within milliseconds) gives
    one line and 128 + the first signal, never a traceback. Only the first
    signal raises; those after it, while the clean-up runs, are ignored.

    Attributes
    ----------
    received : int or None, the first stop signal that arrived
    """

    def __init__(self):
        self.received = None
        self._previous = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for name in STOP_SIGNALS:
                signum = getattr(signal, name, None)  # no SIGHUP on Windows
                if signum is not None and signal.getsignal(signum) is not signal.SIG_IGN:
                    self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc_info):
        for signum, handler in self._previous.items():
            # after a stop the command is ending: signals that follow it (a burst of Ctrl-C, kill
            # sent twice) are ignored to the end, rather than meeting Python's default handler
            signal.signal(signum, signal.SIG_IGN if self.received is not None else handler)
        self._previous.clear()
        return False

    def _handle(self, signum, frame):
        if self.received is not None:
            return  # the first stop is already on its way out: later ones must not interrupt its clean-up
        self.received = signum
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise Stopped(signum)

    def check(self):
        """Raise the stop a library swallowed, if any (:class:`Stopped`)."""
        if self.received is not None:
            raise Stopped(self.received)


def stop_message(signum):
    """The one line the command prints when a signal stopped it."""
    if signum == signal.SIGINT:
        return "warpmorph: interrupted"
    return f"warpmorph: stopped by {signal.Signals(signum).name}"


def print_line(*parts, file=None):
    """print, flushed; a closed stdout becomes :class:`StdoutClosed`."""
    stream = file or sys.stdout
    if stream is None:  # the command started with stdout closed (>&-)
        raise StdoutClosed
    try:
        print(*parts, file=stream, flush=True)
    except BrokenPipeError:
        raise StdoutClosed from None


def stdout_to_devnull():
    """After the reader of stdout left: send what is still buffered nowhere,
    so Python's own flush at exit does not complain."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # stdout without a descriptor (captured in tests)
        pass


#: The stop handlers of the command's current run (main starts a fresh one each run).
_current = StopSignals()


def start_run():
    """A fresh :class:`StopSignals` for one run of the command; the caller enters it (``with``)."""
    global _current
    _current = StopSignals()
    return _current


def check():
    """Raise the stop the current run received, if a library swallowed it (:meth:`StopSignals.check`)."""
    _current.check()


def received():
    """The first stop signal of the current run, or None."""
    return _current.received
