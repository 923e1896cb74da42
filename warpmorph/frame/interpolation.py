"""A batch of many frames from a few: exact frames at Chebyshev nodes in t,
interpolated to every other time.

For times in [0, 1] every entry of an ARAP frame is an entire function of t:
the right-hand side ``g(t)`` sums each face's ``R_j(t theta_j) ((1 - t) c + t
S_j c)`` and the anchors' linear paths, and the frame is a fixed linear map
of ``g(t)`` (one factor, never changed) plus vertices on linear paths. Such a
function is interpolated by a polynomial through K Chebyshev points with an
error that falls faster than any power of K. With ``u = c`` and ``v = S c -
c``, the K-th derivative of a face's share ``R(t theta) (u + t v)`` is
``theta^K R^(K) (u + t v) + K theta^(K-1) R^(K-1) v`` (Leibniz; the factor is
linear in t), at most ``theta^(K-1) (theta + 2 K)`` times the share's size
``max(|c|, |S c|)`` for t in [0, 1] (``|v| <= 2`` sizes; ``theta`` the
largest angle of any face). Through K Chebyshev points of the second kind on
an interval of length h the interpolation error of each share is then at most

    h^K theta^(K-1) (theta + 2 K) / (2^(2K-2) K!)

of its size (twice that for the first kind, whose node polynomial is half as
large). ``node_count`` takes the smallest K that brings this below
``SERIES_TOLERANCE``. That bounds the shares, not the frame, which is a
fixed linear map of them: the check below is what guards the frame. On the
project's meshes the frames' error was about a thousandth of the bound, down
to the round-off of the frames themselves (5e-15 to 1.1e-13 of the bounding
box, ``bench/batch_interpolation.py``, sixth and seventh sessions).

The caller (``ARAPMorph.batch``) also solves one requested time exactly, the
one where the node polynomial is largest (the interpolation error of a smooth
function follows it), and falls back to solving every frame when the two
differ by more than ``CHECK_TOLERANCE``.

The frames are host arrays by then, on every device: ``combine`` sums them
with a native CPU loop on the process's two threads (``kernels/interpolation.py``)
for a CPU morph, and with numpy's matmul for a GPU morph (whose host has the
cores for BLAS's threads and no CPU frames for them to slow).
"""

import math

import numpy as np
import warp as wp

from ..kernels import interpolation as interpolation_kernels
from ..solve import worker
from ..solve.subtrees import pthread_addresses

#: Largest bound on the interpolation error of each face's share, relative to its size.
SERIES_TOLERANCE = 1e-11
#: Most nodes worth taking: beyond, solving every frame costs less or about the same.
MAX_NODES = 32
#: The interpolated frame at the check time may miss the solved one by at most this fraction of the bounding-box
#: diagonal of each vertex's piece (the ends' check allows 1e-8; the frames' round-off was 3e-14 to 8e-14 here).
CHECK_TOLERANCE = 1e-10
#: The check also allows this many times each coordinate's magnitude (``4 eps |x|``, two units in the last
#: place): what the solved frames, rounded there, may already miss by far from the origin (a bar of diagonal
#: 12.7 at 2e7: 2.9e-10 of its box a unit; the misses seen were at most 0.07 of the allowance, review11).
FRAME_ROUND_OFF = 4.0 * np.finfo(np.float64).eps
#: A batch is interpolated only when it has at least this many distinct times per solved frame (nodes and check).
TIMES_PER_SOLVED_FRAME = 2.0
#: A time within this fraction of the nodes' span of a node is that node (its frame differs by less than round-off).
NODE_GAP = 2.0**-60


def node_count(largest_angle, length, tolerance=SERIES_TOLERANCE, most=MAX_NODES):
    """The fewest Chebyshev points (of the second kind) that interpolate every
    face's share within ``tolerance`` of its size (see the module's bound).

    Parameters
    ----------
    largest_angle : float >= 0, the largest ``|theta_j|`` of any face (radians)
    length : float >= 0, the length of the interval of times
    tolerance : float > 0
    most : int, the most points to consider

    Returns
    -------
    int K with 2 <= K <= most, or None where more than ``most`` would be needed
    """
    theta, h = abs(float(largest_angle)), float(length)
    for k in range(2, most + 1):
        # in logs: the powers and the factorial overflow long before the bound underflows
        if theta == 0.0 or h == 0.0:
            return k
        log_bound = (k * math.log(h) + (k - 1) * math.log(theta) + math.log(theta + 2 * k)
                     - (2 * k - 2) * math.log(2.0) - math.lgamma(k + 1))
        if log_bound <= math.log(tolerance):
            return k
    return None


def chebyshev_nodes(start, end, count):
    """``count`` >= 2 Chebyshev points of the second kind on [start, end],
    decreasing from ``end`` to ``start`` (both ends exact), shape (count,)."""
    j = np.arange(count)
    nodes = 0.5 * (start + end) + 0.5 * (end - start) * np.cos(j * np.pi / (count - 1))
    nodes[0], nodes[-1] = end, start
    return nodes


def _gaps(nodes, times):
    """(k, K) float64: ``times[i] - nodes[j]`` in units of the nodes' span."""
    return (times[:, None] - nodes[None, :]) / abs(float(nodes[0] - nodes[-1]))


def node_of(nodes, times):
    """(k,) int: for each time the node it is (within ``NODE_GAP`` of the
    nodes' span; the first such node), -1 for a time between nodes."""
    at_node = np.abs(_gaps(nodes, times)) <= NODE_GAP
    return np.where(at_node.any(axis=1), at_node.argmax(axis=1), -1)


def interpolation_weights(nodes, times):
    """Barycentric weights: row i gives the polynomial through ``nodes`` at
    ``times[i]`` as a combination of the values at the nodes (one 1 where a
    time is a node, as ``node_of`` sees it).

    Parameters
    ----------
    nodes : (K,) float64, ``chebyshev_nodes`` (of a span > 0)
    times : (k,) float64

    Returns
    -------
    (k, K) float64, each row summing to 1 (to round-off); not finite only if
    the span is too small for its gaps to be divided by it
    """
    sign = (-1.0) ** np.arange(nodes.size)
    sign[0] *= 0.5
    sign[-1] *= 0.5
    node = node_of(nodes, times)
    between = node < 0
    weights = np.zeros((times.size, nodes.size))
    weights[between] = sign / _gaps(nodes, times[between])  # in the span's units: 1 / gap cannot overflow
    weights[between] /= weights[between].sum(axis=1, keepdims=True)
    weights[np.flatnonzero(~between), node[~between]] = 1.0
    return weights


def check_index(nodes, times):
    """The index of the time between nodes (``node_of``) where the node
    polynomial ``prod_j |t - nodes[j]|`` is largest, or None when every time
    is a node."""
    between = node_of(nodes, times) < 0
    if not between.any():
        return None
    gap = np.abs(_gaps(nodes, times[between]))
    return int(np.flatnonzero(between)[np.argmax(np.log(gap).sum(axis=1))])


def combine(weights, solved, out, threads, bare=None):
    """``out[i] = solved[0] + sum_{j >= 1} weights[i, j] (solved[j] - solved[0])``:
    the combination with the weights, in differences from the first solved
    frame, so that its round-off follows the frames' motion and not their
    distance from the origin. Each entry is summed over j in increasing order.

    Parameters
    ----------
    weights : (k, K) float64, ``interpolation_weights`` (rows summing to 1; column 0 is not read)
    solved : (K, n, 3) float64 C-contiguous, the solved frames
    out : (k, n, 3) float64 C-contiguous
    threads : 1 or 2, the native loop's threads; None: numpy's matmul (BLAS's threads)
    bare : int or None, a row of ``out`` left as the sum alone (``out[bare] - solved[0]``), to check
    """
    k, count = weights.shape
    flat_out, flat_solved = out.reshape(k, -1), solved.reshape(count, -1)
    bare = -1 if bare is None else int(bare)
    if threads is None:
        base = flat_solved[0]
        np.matmul(weights[:, 1:], flat_solved[1:] - base, out=flat_out)
        np.add(flat_out, base, out=flat_out, where=(np.arange(k) != bare)[:, None])
        return
    create, join = pthread_addresses() if threads == 2 else (0, 0)
    cpu = wp.get_device("cpu")
    wp.launch(interpolation_kernels.cpu_combine_frames_kernel, dim=1,
              inputs=[wp.array(np.ascontiguousarray(weights), dtype=wp.float64, device=cpu, copy=False),
                      wp.array(flat_solved, dtype=wp.float64, device=cpu, copy=False), int(threads),
                      wp.uint64(create), wp.uint64(join), wp.uint64(worker.address() if threads == 2 else 0),
                      bare],
              outputs=[wp.array(flat_out, dtype=wp.float64, device=cpu, copy=False)], device=cpu)
