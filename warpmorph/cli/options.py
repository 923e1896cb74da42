"""Option checks of the ``warpmorph`` command: which times, which ARAP options, which options do not go together."""


def times(args, default_count, between=(0.0, 1.0)):
    """The times asked for: ``--t`` as given, or ``--frames`` (else ``default_count``) evenly spaced from
    ``between[0]`` to ``between[1]``; (k,) float64."""
    import numpy as np

    if args.t is not None:
        return np.asarray(args.t, dtype=np.float64)
    n = args.frames if args.frames is not None else default_count
    return np.linspace(between[0], between[1], n)


def key_range(args):
    """(first, last) key time: ``--times``' ends, else (0, 1)."""
    key_times = getattr(args, "times", None)
    return (0.0, 1.0) if key_times is None else (key_times[0], key_times[-1])


def key_times(args, k):
    """The time of each of ``k`` poses, (k,) float64: ``--times``, else evenly spaced from 0 to 1."""
    import numpy as np

    if getattr(args, "times", None) is not None:
        return np.asarray(args.times, dtype=np.float64)
    return np.linspace(0.0, 1.0, k)


def is_sequence(args, poses):
    """True when the command line asks for a keyframe sequence (more than two poses, ``--times`` or ``--timing``)."""
    return len(poses) > 2 or getattr(args, "times", None) is not None or getattr(args, "timing", None) is not None


def arap_options(args):
    """The ARAPMorph options given on the command line (those left out keep the library's defaults)."""
    options = {}
    if args.device is not None:
        options["device"] = args.device
    if getattr(args, "anchor", None) is not None:
        options["anchor"] = args.anchor
    if getattr(args, "system", None) is not None:
        options["system"] = args.system
    if getattr(args, "area_weighted", False):
        options["area_weighted"] = True
    if not getattr(args, "consistent_rotations", True):
        options["consistent_rotations"] = False
    if not getattr(args, "robust", True):
        options["robust"] = False
    return options


def check_method_options(args):
    """ARAP options with --method linear, and refinement options without
    --method shells, are usage errors, not silently ignored."""
    refining = [flag for flag, on in (("--refine-iterations", getattr(args, "refine_iterations", None) is not None),
                                      ("--bending-weight", getattr(args, "bending_weight", None) is not None),
                                      ("--volume-weight", getattr(args, "volume_weight", None) is not None)) if on]
    if refining and args.method != "shells":
        raise ValueError(f"{', '.join(refining)} {'applies' if len(refining) == 1 else 'apply'} to --method shells")
    if args.method != "linear":
        return
    given = [flag for flag, on in (("--anchor", args.anchor is not None), ("--area-weighted", args.area_weighted),
                                   ("--no-consistent-rotations", not args.consistent_rotations),
                                   ("--no-robust", not args.robust),
                                   ("--system", args.system is not None)) if on]
    if given:
        raise ValueError(f"{', '.join(given)} {'applies' if len(given) == 1 else 'apply'} to ARAP, "
                         f"not to --method linear")
