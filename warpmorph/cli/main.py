"""The ``warpmorph`` command: morph mesh files into frames, animations, pictures and numbers.

Sub-commands: ``morph`` (frame files or one animation file), ``render``
(side-by-side GIF or PNG strip), ``demo`` (the built-in horse), ``info``
(checks and quality numbers). Run ``warpmorph CMD --help`` for the options of
each. The parser is :mod:`.parser`, each command its own module; this one
runs a command and turns how it ended into the exit status. The work is the
library's.

How a run ends: 0 done; 2 an error, one line ``warpmorph: error: ...`` on
stderr (``--debug`` adds the traceback); 128 + the signal number when
stopped by SIGINT (130, Ctrl-C), SIGTERM (143) or SIGHUP (129), one line on
stderr, no partial output file left; 141 (128 + SIGPIPE), silently, when
stdout is closed early (``warpmorph info ... | head -3``).
"""

import argparse
import os
import signal
import sys
import traceback

from ..errors import MeshError
from . import stops
from .parser import EXIT_ERROR, build_parser
from .stops import EXIT_PIPE_CLOSED, StdoutClosed, Stopped, stdout_to_devnull, stop_message
from .values import join_negative_values

# numpy, Warp, trimesh and the morph modules are imported once the signal
# handlers are in place (see main): together they take about 2 s to load.


def _import_library():
    """Load numpy, Warp, trimesh and the morph modules (the slow part of starting)."""
    import numpy  # noqa: F401

    from .. import arap  # noqa: F401


def _one_line(exc):
    text = str(exc) or type(exc).__name__
    if isinstance(exc, OSError) and exc.filename and exc.strerror:
        text = f"{exc.filename}: {exc.strerror}"
    return " ".join(text.split())


def _run(args):
    debug = getattr(args, "debug", False)
    try:
        _import_library()
        stops.check()
        if getattr(args, "device", None) is not None:
            from ..runtime import resolve_device

            resolve_device(args.device)  # a bad --device is an error for either method
        code = int(args.func(args) or 0)
        stops.check()
        try:
            if sys.stdout is not None:  # None: started with stdout closed (>&-)
                sys.stdout.flush()
        except BrokenPipeError:
            raise StdoutClosed from None
        return code
    except BaseException as exc:
        if isinstance(exc, SystemExit):
            raise
        if stops.received() is not None or isinstance(exc, (KeyboardInterrupt, Stopped)):
            # a stop, even one a library swallowed and turned into some other error
            signum = stops.received() or getattr(exc, "signum", signal.SIGINT)
            if debug:
                traceback.print_exc()
            print(stop_message(signum), file=sys.stderr, flush=True)
            return 128 + int(signum)
        if isinstance(exc, StdoutClosed):
            stdout_to_devnull()
            return EXIT_PIPE_CLOSED
        if isinstance(exc, (MeshError, ValueError, OSError, ImportError)):  # ImportError: an optional extra missing
            if debug:
                traceback.print_exc()
            print(f"warpmorph: error: {_one_line(exc)}", file=sys.stderr, flush=True)
            return EXIT_ERROR
        raise


def main(argv=None):
    """Run the ``warpmorph`` command; returns the exit status (see the module docstring).

    Parameters
    ----------
    argv : list of str or None, the arguments after the program name (None: ``sys.argv[1:]``)
    """
    _fill_closed_standard_streams()
    parser = build_parser()
    argv = join_negative_values(sys.argv[1:] if argv is None else [str(a) for a in argv])
    try:
        args, extra = parser.parse_known_args(argv)
        command = _subparser(parser, args.command)
        if extra:  # said by the command's parser, so the message points at its --help
            command.error(f"unrecognized arguments: {' '.join(extra)}")
        if args.command == "info" and len(args.meshes) != 2:
            command.error(f"info takes two mesh files, SRC TGT; got {len(args.meshes)}")
    except SystemExit as exc:  # --help, --version, usage errors
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else EXIT_ERROR)
    with stops.start_run():
        return _run(args)


def _subparser(parser, command):
    """The parser of sub-command ``command``."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices[command]
    raise AssertionError("no sub-commands")  # not reached


def _fill_closed_standard_streams():
    """Put /dev/null on a closed stdin, stdout or stderr (``>&-``), so that no file
    the command opens later gets descriptor 0, 1 or 2 and receives stray output."""
    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:
            null = os.open(os.devnull, os.O_RDWR)
            if null != fd:
                os.dup2(null, fd)
                os.close(null)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
