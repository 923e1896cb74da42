"""``"subtrees"``, the CPU default: the factor in postorder, both passes split over two threads by subtree."""

import ctypes
import functools
import heapq
import os

import numpy as np
import warp as wp

from ..kernels import subtree_solve as ks
from . import worker
from .base import Solver, _csr_of_lower, _flat, _float64, _int32
from .supernodes import find_supernodes, postordered
from .timed_choice import TimedChoice

#: Threads of one solve at most (the kernel splits the tree in two).
MAX_THREADS = 2
#: Threads when none are asked for: the environment's WARPMORPH_SOLVE_THREADS,
#: else 2. With a core free, two threads took 0.57x (tube, 92k vertices) and
#: 0.65x (bar, 99k) of one thread's time; while this session got only about
#: one core of the shared machine they cost 0-10 % (bench/NOTES.md, issue 18):
#: set 1 on a machine that is always busy.
THREADS_VARIABLE = "WARPMORPH_SOLVE_THREADS"
#: A solve may run on two threads only when the factor's entries times the
#: frames solved reach this; above it one or two threads, whichever was faster
#: lately (``adaptive``). Below it, starting and joining the second thread
#: costs about what it saves. Two threads against one, one frame: the face scan
#: (0.94M entries) 0.72x, 0.87x, 0.98x and 1.11x at load 0.3, 0.9, 1.25 and
#: 2-2.8; the horse (0.15M) 0.89x at load 0.3, 2.5x at load 1.7.
PARALLEL_WORK = 100_000


def default_threads():
    """Threads of a solve when none are asked for (``THREADS_VARIABLE``, else 2)."""
    value = os.environ.get(THREADS_VARIABLE, "2").strip()
    if value not in ("1", "2"):
        raise ValueError(f"{THREADS_VARIABLE} must be 1 or 2, got {value!r}")
    return int(value)


@functools.cache
def pthread_addresses():
    """Addresses of ``pthread_create`` and ``pthread_join`` for the native
    kernels that start a second thread, or (0, 0) where there are none."""
    try:
        libc = ctypes.CDLL(None)
        return (ctypes.cast(libc.pthread_create, ctypes.c_void_p).value,
                ctypes.cast(libc.pthread_join, ctypes.c_void_p).value)
    except (OSError, AttributeError):
        return 0, 0


def _cpus():
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def cpu_threads():
    """Threads a native CPU loop may use: ``default_threads()``, at most the
    CPUs this process may use, 1 without POSIX threads."""
    return min(default_threads(), _cpus()) if pthread_addresses()[0] else 1


class SubtreeLDL(Solver):
    """An ``L D L^T`` factor in a postorder of its elimination tree, both
    substitutions in one Warp kernel on the CPU, on two threads: the tree is
    split into disjoint subtrees for each thread and a top above them
    (``kernels/subtree_solve.py``). Exact to round-off; deterministic (the
    split is fixed at set-up, so every call sums in the same order).

    Parameters
    ----------
    factor : LDLFactor (``warpmorph.solve.factor``), made by the caller (see
        ``warpmorph.solve.ordering.choose_factor``)
    threads : 1 or 2 (at most the CPUs this process may use), or None:
        ``default_threads()``; a solve uses two only when its work (factor
        entries times frames) reaches ``PARALLEL_WORK``

    Attributes
    ----------
    threads : int, threads of a solve large enough (1 or 2; may be set between solves)
    parallel_work : int, ``PARALLEL_WORK``: a solve of k frames may take
        ``threads`` threads when ``factor_nnz * k`` reaches it, else one
    adaptive : bool, default True: such a solve takes one or two threads,
        whichever was measured faster lately (``warpmorph.solve.timed_choice``;
        both give the same solution bitwise), unless the caller passes them
        (an ``ARAPMorph`` CPU frame: ``FrameBuffers.frame_choice``); False:
        always ``threads``, and ARAPMorph's frames choose per stage
    parallel_share : float, fraction of the factor's entries in the two
        threads' subtrees (the rest, the top, runs on one thread)
    order_name : str or None, the order the factor was made in (set by make_solver)
    """

    name = "subtrees"

    def __init__(self, factor, threads=None):
        self.device = wp.get_device("cpu")
        self.order_name = None
        position, lower, diag = postordered(factor)
        self.size, self.position, self.factor_nnz = int(lower.shape[0]), position, int(lower.nnz)
        if threads is None:
            threads = default_threads()
        if threads not in (1, 2):
            raise ValueError(f"threads must be 1 or 2, got {threads!r}")
        self.threads = min(threads, _cpus())
        self.parallel_work = PARALLEL_WORK
        self._create, self._join = pthread_addresses()
        self._launches = {}
        self.adaptive = True
        self._choices = {}
        if self._create == 0:
            self.threads = 1
        supernodes = find_supernodes(lower, relax=None)
        ranges, split, top = split_subtrees(supernodes)
        columns = np.diff(lower.indptr)
        top_cols = np.concatenate([np.arange(supernodes.start[k], supernodes.start[k + 1]) for k in top]
                                  or [np.zeros(0, np.int64)])
        self.parallel_share = 1.0 - float(columns[top_cols].sum() / max(columns.sum(), 1))
        top_rows = _csr_of_lower(lower)[top_cols]  # the forward pass's top rows gather (kernels/subtree_solve.py)
        lower.sort_indices()
        cpu = self.device
        self._inputs = [
            _int32(top_rows.indptr, cpu), _int32(top_rows.indices, cpu), _float64(top_rows.data, cpu),
            _int32(lower.indptr, cpu), _int32(lower.indices, cpu), _float64(lower.data, cpu),
            _float64(1.0 / diag, cpu), _int32(supernodes.start[ranges].ravel(), cpu), int(split),
            _int32(top_cols, cpu),
        ]

    def solve(self, rhs, threads=None):
        """``rhs`` ((m, k) vec3d) solved in place; ``threads`` (1 or 2) where
        the work may split: taken as given (None: by ``adaptive``)."""
        k = rhs.shape[1]
        if not (self.threads == 2 and self.factor_nnz * k >= self.parallel_work):
            self._solve(rhs, 1)
        elif threads is not None:
            self._solve(rhs, threads)
        elif self.adaptive:  # one or two threads, whichever was faster lately: the same solution bitwise
            self._choice(("solve", k)).timed(lambda threads: self._solve(rhs, threads))
        else:
            self._solve(rhs, 2)

    def _solve(self, rhs, threads):
        k = rhs.shape[1]
        self._launch((rhs.ptr, rhs.shape, threads), lambda: [*self._thread_arguments(threads), 3 * k, _flat(rhs), 0,
                                                              _flat(rhs)])

    def solve_pair(self, rhs, rhs_b):
        """``solve(rhs)`` and ``solve(rhs_b)`` ((m, k) and (m, kb) vec3d), each
        whole on a thread of its own where ``threads`` is 2 and the work
        reaches ``parallel_work`` (always then, not by measurement: two sets
        of frames did not lose with the other core busy, bench/NOTES.md): no
        split, no join inside a pass, and each solution bitwise the
        one-thread solve's."""
        k, kb = rhs.shape[1], rhs_b.shape[1]

        def run(threads):
            self._launch((rhs.ptr, rhs.shape, rhs_b.ptr, rhs_b.shape, threads),
                         lambda: [*self._thread_arguments(threads), 3 * k, _flat(rhs), 3 * kb, _flat(rhs_b)])

        run(self.threads if self.factor_nnz * (k + kb) >= self.parallel_work else 1)

    def _thread_arguments(self, threads):
        """The kernel's threads, create, join and worker arguments (the helper
        thread, ``warpmorph.solve.worker``, only for two threads)."""
        helper = worker.address() if threads == 2 else 0
        return [threads, wp.uint64(self._create), wp.uint64(self._join), wp.uint64(helper)]

    def _choice(self, key):
        """The TimedChoice of solves of one shape (made on first use)."""
        choice = self._choices.get(key)
        if choice is None:
            choice = self._choices.setdefault(key, TimedChoice())
        return choice

    def _launch(self, key, arguments):
        """The kernel on the arrays and threads of ``key``; its launch is
        recorded once per key (a replay packs no arguments: the frame buffers
        are solved again and again). The key holds the arrays' addresses and
        shapes, all the launch depends on: a later array at the same address
        and shape is the same launch."""
        launch = self._launches.get(key)
        if launch is None:
            if len(self._launches) >= 32:  # callers with ever new arrays: start over
                self._launches.clear()
            launch = self._launches[key] = wp.launch(ks.split_solve_kernel, dim=1,
                                                     inputs=self._inputs + arguments(), device=self.device,
                                                     record_cmd=True)
        launch.launch()


def split_subtrees(sn, parts=2):
    """Disjoint subtrees of the supernodal tree for ``parts`` threads, and the top above them.

    Starting from the roots, the heaviest subtree is replaced by its
    children (its root joins the top) as long as that can lower the estimated
    cost ``top + max(heaviest subtree, the rest / parts)``; the subtrees of the
    best step go to the threads heaviest first, each to the lighter one. A
    supernode weighs its block's entries plus its rows.

    Parameters
    ----------
    sn : Supernodes of a postordered factor (every subtree a contiguous range)
    parts : int

    Returns
    -------
    ranges : (q, 2) int64, supernodes ``[lo, hi)`` of each subtree, thread 0's first
    split : int, ranges ``[0, split)`` are thread 0's (for parts = 2)
    top : (t,) int64, the supernodes in no subtree, increasing
    """
    s = sn.count
    work = (sn.height * sn.width + sn.height).astype(np.float64).tolist()
    parent = sn.parent.tolist()
    subtree_work, size = list(work), [1] * s
    children = [[] for _ in range(s)]
    for k in range(s):  # children before parents
        p = parent[k]
        if p >= 0:
            subtree_work[p] += subtree_work[k]
            size[p] += size[k]
            children[p].append(k)
    # split the heaviest subtree while the estimate top + max(heaviest, rest / parts) can still fall;
    # the subtrees of the best step go to the threads heaviest first, each to the lighter
    heap = [(-subtree_work[k], k) for k in range(s) if parent[k] < 0]
    heapq.heapify(heap)
    rest = sum(subtree_work[k] for _, k in heap)
    top, top_work, best = [], 0.0, (np.inf, 0)
    while heap:
        cost = top_work + max(-heap[0][0], rest / parts)
        if cost < best[0]:
            best = (cost, len(top))
        _, heaviest = heap[0]
        if not children[heaviest] or top_work + work[heaviest] >= best[0]:
            break
        heapq.heappop(heap)
        top.append(heaviest)
        top_work += work[heaviest]
        rest -= subtree_work[heaviest]
        for c in children[heaviest]:
            heapq.heappush(heap, (-subtree_work[c], c))
            rest += subtree_work[c]
    top = top[:best[1]]
    in_top = set(top)
    roots = [k for k in range(s) if parent[k] < 0]
    candidates, stack = [], list(roots)
    while stack:  # the subtrees just below the top
        k = stack.pop()
        if k in in_top:
            stack.extend(children[k])
        else:
            candidates.append(k)
    bins, load = [[] for _ in range(parts)], [0.0] * parts
    for k in sorted(candidates, key=lambda k: -subtree_work[k]):
        lighter = load.index(min(load))
        bins[lighter].append(k)
        load[lighter] += subtree_work[k]
    bins = [sorted(b) for b in bins]
    top = sorted(top)
    ranges = np.asarray([(k - size[k] + 1, k + 1) for b in bins for k in b], dtype=np.int64).reshape(-1, 2)
    covered = np.zeros(s, dtype=np.int64)
    for lo, hi in ranges:
        covered[lo:hi] += 1
    covered[np.asarray(top, dtype=np.int64)] += 1
    if not (covered == 1).all():
        raise ValueError("the supernodes are not in postorder: a subtree is not a contiguous range")
    return ranges, len(bins[0]), np.asarray(top, dtype=np.int64)
