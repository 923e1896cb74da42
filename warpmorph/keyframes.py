"""Keyframe sequences: piecewise ARAP (or linear) through K >= 2 conforming poses."""

import numpy as np

from .arap import ARAPMorph
from .errors import MeshError
from .linear import LinearMorph
from .mesh_checks import check_faces, check_flag, check_nondegenerate, check_out, check_points, check_time, check_times

TIMINGS = ("linear", "ease")
METHODS = ("arap", "linear")


class KeyframeMorph:
    """Animation through a sequence of conforming poses, ARAP or linear.

    Between neighbouring keys ``i`` and ``i + 1`` the frame is the morph of
    that pair (``method="arap"``: one :class:`ARAPMorph` per segment, set up
    and factorised once; ``"linear"``: one :class:`LinearMorph`, every vertex
    on the straight line between the two keys) at the segment's local time
    ``s`` in [0, 1]; at every key time the frame is that key's pose exactly.

    Parameters
    ----------
    poses : sequence of K >= 2 (n, 3) array_like, vertex positions of each key
    faces : (f, 3) array_like of int, shared by all poses
    times : (K,) array_like of strictly increasing finite numbers, the time of
        each key; None: 0, 1, ..., K - 1
    timing : how time runs inside a segment
        "linear" (default): ``s`` proportional to time. Each segment is run at
        its own constant pace, so the velocity jumps at the keys.
        "ease": ``s = 6u^5 - 15u^4 + 10u^3`` of the linear ``u``: velocity and
        acceleration are continuous, and zero, at every key, so nothing jerks
        there. The path is the plain piecewise ARAP path; the motion slows
        into each key and out again. (No change of timing alone can do
        better: the two segments meeting at a key generally leave it in
        different directions, so any velocity that is continuous there is zero.)
    method : "arap" (default) or "linear", the morph of each segment
    **arap_options : passed to every segment's :class:`ARAPMorph` (anchor,
        device, system, area_weighted, consistent_rotations, robust, solver); none are
        accepted with ``method="linear"``

    Times before the first key hold the first pose, times after the last hold
    the last.

    Attributes
    ----------
    times : (K,) float64
    method : str
    faces : (f, 3) int32
    n_vertices : int
    segments : list of K - 1 :class:`ARAPMorph` (or :class:`LinearMorph`)
    """

    def __init__(self, poses, faces, times=None, timing="linear", method="arap", **arap_options):
        if isinstance(poses, np.ndarray) and poses.ndim == 3:
            poses = list(poses)
        if not isinstance(poses, (list, tuple)):
            raise ValueError(f"poses must be a list of (n, 3) arrays, got {type(poses).__name__}")
        if len(poses) < 2:
            raise ValueError(f"a keyframe morph needs at least 2 poses, got {len(poses)}")
        if timing not in TIMINGS:
            raise ValueError(f"timing must be one of {TIMINGS}, got {timing!r}")
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if method == "linear" and arap_options:
            raise ValueError(f"ARAP options {sorted(arap_options)} do not apply to method='linear'")
        self.timing = timing
        self.method = method
        self.poses = [check_points(p, f"key {i}") for i, p in enumerate(poses)]
        n = self.poses[0].shape[0]
        for i, p in enumerate(self.poses):
            if p.shape[0] != n:
                raise MeshError(
                    f"key {i} has {p.shape[0]} vertices but key 0 has {n}: the poses do not conform"
                )
        self.faces = check_faces(faces, n)
        for i, p in enumerate(self.poses):  # here, so that a bad face is reported with its key's number
            check_nondegenerate(p, self.faces, f"key {i}")
        k = len(self.poses)
        self.times = self._check_key_times(times, k)

        if method == "arap":
            self.segments = [
                ARAPMorph(self.poses[i], self.poses[i + 1], self.faces, **arap_options) for i in range(k - 1)
            ]
        else:
            self.segments = [LinearMorph(self.poses[i], self.poses[i + 1], self.faces) for i in range(k - 1)]

    @staticmethod
    def _check_key_times(times, k):
        if times is None:
            return np.arange(k, dtype=np.float64)
        arr = check_times(times)
        if arr.shape[0] != k:
            raise ValueError(f"need one time per pose: {k} poses, {arr.shape[0]} times")
        steps = np.diff(arr)
        bad = np.flatnonzero(~(steps > 0))
        if bad.size:
            i = bad[0]
            raise ValueError(
                f"key times must increase strictly: key {i + 1} is at {arr[i + 1]}, key {i} at {arr[i]}"
            )
        return arr

    # -- frames -----------------------------------------------------------

    def _locate(self, times):
        """Segment index and local time ``u`` in [0, 1] of each time (clamped to the keys)."""
        t = np.clip(times, self.times[0], self.times[-1])
        seg = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.segments) - 1)
        u = (t - self.times[seg]) / (self.times[seg + 1] - self.times[seg])
        return seg, np.clip(u, 0.0, 1.0)

    def _frames(self, times, out, interpolate=True):
        seg, u = self._locate(times)
        s = u * u * u * (u * (6.0 * u - 15.0) + 10.0) if self.timing == "ease" else u
        options = {"interpolate": interpolate} if self.method == "arap" else {}
        for i in np.unique(seg):
            pick = np.flatnonzero(seg == i)
            if pick[-1] - pick[0] + 1 == pick.size:  # a run of times (all, or sorted ones): straight into out
                self.segments[i].batch(s[pick], out=out[pick[0]:pick[-1] + 1], **options)
            else:  # scattered times: through a scratch array, not one for the segment to keep
                out[pick] = self.segments[i].batch(s[pick], out=np.empty((pick.size,) + out.shape[1:]), **options)
        # the keys themselves, exactly
        at_start, at_end = s == 0.0, s == 1.0
        for where, key in ((at_start, seg), (at_end, seg + 1)):
            for j in np.flatnonzero(where):
                out[j] = self.poses[key[j]]
        return out

    def __call__(self, t, out=None):
        """The frame at time ``t``, (n, 3) float64; into ``out`` if given
        (a (n, 3) float64 C-contiguous array, as for ``ARAPMorph``)."""
        t = check_time(t)
        out = check_out(out, self.poses[0].shape)
        self._frames(np.array([t]), out[None])
        return out

    def batch(self, ts, out=None, interpolate=True):
        """Frames at many times, (k, n, 3) float64; one solve per segment
        touched; into ``out`` ((k, n, 3) float64) if given. ``interpolate``:
        as for ``ARAPMorph.batch``, per segment (False: every frame solved)."""
        times = check_times(ts)
        interpolate = check_flag(interpolate, "interpolate")
        out = check_out(out, (times.size,) + self.poses[0].shape)
        if times.size:
            self._frames(times, out, interpolate)
        return out

    def release_outputs(self):
        """Let go of any memory the segments keep from dropped batch outputs
        (``ARAPMorph.release_outputs``; nothing for linear segments)."""
        for segment in self.segments:
            release = getattr(segment, "release_outputs", None)
            if release is not None:
                release()

    @property
    def n_keys(self):
        """Number of key poses, K."""
        return len(self.poses)

    @property
    def n_vertices(self):
        """Vertices of every pose (and frame), n."""
        return self.poses[0].shape[0]
