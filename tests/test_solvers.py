"""The solvers of ``warpmorph.solve.solvers`` against scipy's own sparse solves, on
a system matrix assembled by the numpy reference and on a random sparse SPD
matrix; the chain schedule of the level-scheduled solve as an invariant; the
nested-dissection order."""

import importlib.util
import signal

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import warp as wp

from warpmorph import shapes
from warpmorph.reference import ReferenceARAP
from warpmorph.runtime import resolve_device
from warpmorph.solve import ordering, solvers
from warpmorph.solve.cholmod import CholmodSolver
from warpmorph.solve.factor import LDLFactor
from warpmorph.solve.levels import LevelScheduledLDL, elimination_chains
from warpmorph.solve.sequential import SequentialLDL
from warpmorph.solve.subtrees import SubtreeLDL, split_subtrees
from warpmorph.solve.supernodes import find_supernodes, postordered

HAVE_CHOLESPY = importlib.util.find_spec("cholespy") is not None
needs_cholespy = pytest.mark.skipif(not HAVE_CHOLESPY, reason='cholespy is not installed (pip install "warpmorph[cholmod]")')
HAVE_CUDA = wp.get_cuda_device_count() > 0
needs_cuda = pytest.mark.skipif(not HAVE_CUDA, reason="no CUDA device")


def bar_system():
    """``H_ff`` of a bent bar, assembled by the numpy reference (reduced
    system), and a position for each free unknown (the vertex's own)."""
    vertices, faces = shapes.bar(10, 2, 2)
    reference = ReferenceARAP(vertices, shapes.bend(vertices, 1.2), faces, system="reduced")
    return sp.csc_matrix(reference.H_ff), vertices[reference.free]


def random_spd(m=120, density=0.04, seed=3):
    """A random sparse symmetric positive definite matrix (diagonally dominant)."""
    rng = np.random.default_rng(seed)
    a = sp.random(m, m, density=density, random_state=rng, format="csr")
    a = a + a.T
    dominance = np.asarray(abs(a).sum(axis=1)).ravel() + rng.uniform(0.5, 1.5, m)
    return sp.csc_matrix(a + sp.diags(dominance))


BAR_H, BAR_POINTS = bar_system()
RANDOM_H = random_spd()
RANDOM_POINTS = np.random.default_rng(5).uniform(size=(RANDOM_H.shape[0], 3))


def make(name, matrix, points):
    if name == "sequential":
        return SequentialLDL(matrix)
    if name == "levels-mmd":
        return LevelScheduledLDL(matrix, "cpu")
    if name == "levels-nd":
        return LevelScheduledLDL(matrix, "cpu", points=points)
    if name == "cholmod":
        return CholmodSolver(matrix)
    if name.startswith("subtrees"):
        order = ordering.nested_dissection(matrix, points) if name.endswith("nd") else None
        return two_threads_always(SubtreeLDL(LDLFactor(matrix, pre_order=order), threads=int(name[8])))
    raise AssertionError(name)


def two_threads_always(solver):
    """``solver`` taking its threads for any solve, however small (these matrices
    are), never one by measurement."""
    solver.parallel_work, solver.adaptive = 0, False
    return solver


SOLVER_NAMES = ["sequential", "subtrees1", "subtrees2", "subtrees2-nd", "levels-mmd", "levels-nd", pytest.param("cholmod", marks=needs_cholespy)]
MATRICES = {"bar": (BAR_H, BAR_POINTS), "random": (RANDOM_H, RANDOM_POINTS)}


def solve_with(solver, rhs):
    """Solve ``H x = rhs`` ((m, k, 3), unknown order) with ``solver`` in its
    own row order; returns x in unknown order."""
    m, k, _ = rhs.shape
    position = np.asarray(solver.position)
    assert sorted(position.tolist()) == list(range(m)), "position is not a permutation"
    in_rows = np.empty_like(rhs)
    in_rows[position] = rhs
    array = wp.array(in_rows, dtype=wp.vec3d, device=solver.device)
    assert array.shape == (m, k)
    solver.solve(array)
    wp.synchronize_device(solver.device)
    return array.numpy()[position]


@pytest.mark.parametrize("matrix_name", sorted(MATRICES))
@pytest.mark.parametrize("name", SOLVER_NAMES)
@pytest.mark.parametrize("k", [1, 5])
def test_solver_matches_spsolve(name, matrix_name, k):
    matrix, points = MATRICES[matrix_name]
    m = matrix.shape[0]
    rhs = np.random.default_rng(k + m).standard_normal((m, k, 3))
    solver = make(name, matrix, points)
    assert solver.size == m
    got = solve_with(solver, rhs)
    expected = spla.spsolve(matrix, rhs.reshape(m, 3 * k)).reshape(m, k, 3)
    assert np.linalg.norm(got - expected) <= 1e-10 * np.linalg.norm(expected)
    # and the solution solves the system
    residual = matrix @ got.reshape(m, 3 * k) - rhs.reshape(m, 3 * k)
    assert np.linalg.norm(residual) <= 1e-10 * np.linalg.norm(rhs)


@pytest.mark.parametrize("pre_order", ["mmd", "nested_dissection"])
def test_ldl_factor_superlu_solve_matches_spsolve(pre_order):
    order = None if pre_order == "mmd" else ordering.nested_dissection(BAR_H, BAR_POINTS)
    factor = LDLFactor(BAR_H, pre_order=order)
    rhs = np.random.default_rng(1).standard_normal((BAR_H.shape[0], 4))
    expected = spla.spsolve(BAR_H, rhs)
    got = factor.solve_superlu(rhs)
    assert np.linalg.norm(got - expected) <= 1e-10 * np.linalg.norm(expected)
    # L D L^T in position order rebuilds H
    lower = factor.lower + sp.eye(factor.size)
    rebuilt = (lower @ sp.diags(factor.diag) @ lower.T).toarray()
    dense = BAR_H.toarray()
    position = np.asarray(factor.position)
    np.testing.assert_allclose(rebuilt[np.ix_(position, position)], dense, rtol=0, atol=1e-12 * abs(dense).max())


@pytest.mark.parametrize("name", SOLVER_NAMES)
def test_solver_agrees_with_superlu_of_its_own_factor(name):
    solver = make(name, BAR_H, BAR_POINTS)
    m = solver.size
    rhs = np.random.default_rng(9).standard_normal((m, 5, 3))
    got = solve_with(solver, rhs)
    expected = LDLFactor(BAR_H).solve_superlu(rhs.reshape(m, 15)).reshape(m, 5, 3)
    assert np.linalg.norm(got - expected) <= 1e-10 * np.linalg.norm(expected)


def test_sequential_and_levels_report_factor_size():
    for name in ("sequential", "levels-mmd", "levels-nd"):
        solver = make(name, BAR_H, BAR_POINTS)
        assert solver.factor_nnz == solver.factor.lower.nnz > 0


# -- choosing a solver ------------------------------------------------------


def test_auto_is_subtrees_on_the_cpu_in_the_order_that_fills_least():
    solver = solvers.make_solver("auto", BAR_H, resolve_device("cpu"), points=BAR_POINTS)
    assert isinstance(solver, SubtreeLDL)
    assert solver.name == "subtrees"
    _, _, fills = ordering.choose_factor(BAR_H)
    assert solver.factor_nnz == min(f.nnz for f in fills if f.name == solver.order_name)
    assert solver.factor_nnz <= min(f.nnz for f in fills) / (1.0 - ordering.MIN_GAIN)


# -- the subtree split --------------------------------------------------------


def block_diagonal_spd():
    """Three decoupled random SPD blocks: a forest of three trees."""
    return sp.csc_matrix(sp.block_diag([random_spd(40, seed=s) for s in (1, 2, 3)]))


@pytest.mark.parametrize("matrix", [BAR_H, RANDOM_H, block_diagonal_spd()], ids=["bar", "random", "forest"])
def test_split_covers_every_supernode_once_and_keeps_subtrees_apart(matrix):
    _, lower, _ = postordered(LDLFactor(matrix))
    sn = find_supernodes(lower, relax=None)
    ranges, split, top = split_subtrees(sn)
    owner = np.full(sn.count, -1)
    for q, (lo, hi) in enumerate(ranges):
        assert (owner[lo:hi] == -1).all()
        owner[lo:hi] = 0 if q < split else 1
    assert (owner[top] == -1).all() and (owner >= 0).sum() + top.size == sn.count
    # a supernode of a thread's subtree has its parent in the same thread or in the top
    for k in range(sn.count):
        p = sn.parent[k]
        if owner[k] >= 0 and p >= 0:
            assert owner[p] in (owner[k], -1)
        if owner[k] == -1 and p >= 0:
            assert owner[p] == -1  # the top is closed under parents


@pytest.mark.parametrize("k", [1, 4])
def test_two_threads_give_the_one_thread_solution_bitwise(k):
    matrix = block_diagonal_spd() + sp.csc_matrix(sp.random(120, 120, 0.01, random_state=4) * 0.01)
    matrix = sp.csc_matrix(matrix + matrix.T)
    rhs = np.random.default_rng(k).standard_normal((120, k, 3))
    one, two = (two_threads_always(SubtreeLDL(LDLFactor(matrix), threads=t)) for t in (1, 2))
    got_one, got_two = solve_with(one, rhs), solve_with(two, rhs)
    assert np.array_equal(got_one, got_two)
    expected = spla.spsolve(matrix, rhs.reshape(120, 3 * k)).reshape(120, k, 3)
    assert np.linalg.norm(got_two - expected) <= 1e-10 * np.linalg.norm(expected)
    assert 0.0 < two.parallel_share <= 1.0


@pytest.mark.parametrize("threads", [1, 2])
def test_a_pair_of_right_hand_sides_gets_each_its_own_solve_bitwise(threads):
    """solve_pair(a, b), each on a thread of its own: a and b as solve() gives
    them alone (one thread, bitwise), whatever their widths."""
    rng = np.random.default_rng(7)
    solver = two_threads_always(SubtreeLDL(LDLFactor(BAR_H), threads=threads))
    one = SubtreeLDL(LDLFactor(BAR_H), threads=1)
    m = BAR_H.shape[0]
    for k, kb in ((1, 1), (4, 3), (2, 5)):
        a, b = rng.standard_normal((m, k, 3)), rng.standard_normal((m, kb, 3))
        rhs, rhs_b = wp.array(a, dtype=wp.vec3d, device="cpu"), wp.array(b, dtype=wp.vec3d, device="cpu")
        alone, alone_b = wp.array(a, dtype=wp.vec3d, device="cpu"), wp.array(b, dtype=wp.vec3d, device="cpu")
        solver.solve_pair(rhs, rhs_b)
        one.solve(alone)
        one.solve(alone_b)
        assert np.array_equal(rhs.numpy(), alone.numpy())
        assert np.array_equal(rhs_b.numpy(), alone_b.numpy())
        position = np.asarray(solver.position)  # row of each unknown
        expected = spla.spsolve(BAR_H, b[position].reshape(m, 3 * kb)).reshape(m, kb, 3)
        assert np.linalg.norm(rhs_b.numpy()[position] - expected) <= 1e-10 * np.linalg.norm(expected)


# -- choosing the order by fill ------------------------------------------------


@pytest.mark.parametrize("order_name", ["mmd", "nd", "natural"])
def test_symbolic_fill_counts_the_nonzeros_of_the_real_factor(order_name):
    order = {"mmd": None, "nd": ordering.nested_dissection(BAR_H, BAR_POINTS),
             "natural": np.arange(BAR_H.shape[0])}[order_name]
    factor = LDLFactor(BAR_H, pre_order=order)
    fill = ordering.symbolic_fill(BAR_H, np.argsort(factor.position))
    assert fill.nnz == factor.lower.nnz
    parent = np.full(factor.size, -1)
    lower = factor.lower
    has = np.diff(lower.indptr) > 0
    parent[has] = lower.indices[lower.indptr[:-1][has]]
    depth = np.ones(factor.size, dtype=int)
    for j in range(factor.size):
        if parent[j] >= 0:
            depth[parent[j]] = max(depth[parent[j]], depth[j] + 1)
    assert fill.height == depth.max()


def test_choose_factor_prefers_the_shallow_order_for_a_level_schedule():
    factor, name, fills = ordering.choose_factor(BAR_H, BAR_POINTS, prefer_shallow=True)
    by_name = {f.name: f for f in fills}
    assert "nd" in by_name and name in by_name
    assert by_name[name].nnz <= 1.5 * min(f.nnz for f in fills)
    assert by_name[name].height == min(f.height for f in fills if f.nnz <= 1.5 * min(g.nnz for g in fills))
    assert factor.lower.nnz == by_name[name].nnz


def test_make_solver_levels_on_the_cpu_uses_the_points():
    solver = solvers.make_solver("levels", BAR_H, resolve_device("cpu"), points=BAR_POINTS)
    assert isinstance(solver, LevelScheduledLDL)
    order = ordering.nested_dissection(BAR_H, BAR_POINTS)
    assert solver.factor.nnz == LDLFactor(BAR_H, pre_order=order).nnz


@pytest.mark.parametrize("bad", ["cg", "superlu", "", "Sequential", None, 3])
def test_bad_solver_names_raise_naming_the_choices(bad):
    with pytest.raises(ValueError) as info:
        solvers.make_solver(bad, BAR_H, resolve_device("cpu"))
    message = str(info.value)
    for choice in solvers.SOLVERS:
        assert repr(choice) in message or choice in message
    assert repr(bad) in message


@pytest.mark.parametrize("bad", ["cg", "superlu"])
def test_arap_morph_rejects_bad_solver_names(bad):
    from warpmorph import ARAPMorph

    vertices, faces = shapes.bar(4, 1, 1)
    with pytest.raises(ValueError) as info:
        ARAPMorph(vertices, vertices * 1.1, faces, device="cpu", solver=bad)
    for choice in solvers.SOLVERS:
        assert choice in str(info.value)


@needs_cuda
@pytest.mark.parametrize("name", ["subtrees", "sequential", "cholmod"])
def test_cpu_only_solvers_refuse_cuda(name):
    with pytest.raises(ValueError, match="CPU"):
        solvers.make_solver(name, BAR_H, resolve_device("cuda:0"))


# -- the chain schedule -------------------------------------------------------


def check_chain_schedule(lower):
    """Every row's forward dependencies (its entries in the strictly lower
    factor, by rows) lie in a chain of a lower level, or earlier in its own
    chain; chains are contiguous runs of increasing rows."""
    chain_of, level = elimination_chains(lower)
    m = lower.shape[0]
    assert chain_of.shape == (m,)
    assert chain_of.min() >= 0 and chain_of.max() == level.size - 1
    rows = sp.csr_matrix(lower)
    for r in range(m):
        deps = rows.indices[rows.indptr[r]:rows.indptr[r + 1]]
        c = chain_of[r]
        same = deps[chain_of[deps] == c]
        other = deps[chain_of[deps] != c]
        assert (same < r).all(), f"row {r} depends on a later row of its own chain"
        assert (level[chain_of[other]] < level[c]).all(), f"row {r} depends on a chain of its own level or above"
    # the backward pass reads the same entries transposed: a row depends on
    # the rows below it, which must be in a higher level or later in its chain
    columns = sp.csc_matrix(lower)
    for j in range(m):
        below = columns.indices[columns.indptr[j]:columns.indptr[j + 1]]
        c = chain_of[j]
        same = below[chain_of[below] == c]
        other = below[chain_of[below] != c]
        assert (same > j).all()
        assert (level[chain_of[other]] > level[c]).all()
    return chain_of, level


@pytest.mark.parametrize("matrix_name", sorted(MATRICES))
@pytest.mark.parametrize("nested", [False, True])
def test_elimination_chains_respect_dependencies(matrix_name, nested):
    matrix, points = MATRICES[matrix_name]
    order = ordering.nested_dissection(matrix, points) if nested else None
    check_chain_schedule(LDLFactor(matrix, pre_order=order).lower)


def test_elimination_chains_of_a_path_is_one_chain():
    # tridiagonal matrix: the elimination tree is a path, one chain, one level
    m = 30
    matrix = sp.diags([-np.ones(m - 1), 4 * np.ones(m), -np.ones(m - 1)], [-1, 0, 1], format="csc")
    chain_of, level = check_chain_schedule(LDLFactor(matrix, pre_order=np.arange(m)).lower)
    assert level.size == 1 and (chain_of == 0).all()


def test_elimination_chains_of_a_diagonal_matrix_are_independent():
    m = 12
    chain_of, level = check_chain_schedule(LDLFactor(sp.identity(m, format="csc")).lower)
    assert level.size == m and (level == 0).all()


def test_nested_dissection_of_a_bar_gives_few_levels():
    vertices, faces = shapes.bar(40, 3, 3)
    reference = ReferenceARAP(vertices, shapes.bend(vertices, 1.0), faces, system="reduced")
    matrix, points = sp.csc_matrix(reference.H_ff), vertices[reference.free]
    solver = LevelScheduledLDL(matrix, "cpu", points=points)
    m = matrix.shape[0]
    assert solver.levels <= m / 25, (solver.levels, m)  # 8 levels for 499 rows, measured
    assert solver.launches == (solver.levels, solver.levels)
    chain_of, level = check_chain_schedule(solver.factor.lower)
    assert solver.levels == level.max() + 1
    assert solver.chains == level.size
    assert solver.longest_chain == np.bincount(chain_of).max()
    rhs = np.random.default_rng(2).standard_normal((m, 2, 3))
    got = solve_with(solver, rhs)
    expected = spla.spsolve(matrix, rhs.reshape(m, 6)).reshape(m, 2, 3)
    assert np.linalg.norm(got - expected) <= 1e-10 * np.linalg.norm(expected)


# -- nested dissection ----------------------------------------------------------


@pytest.mark.parametrize("leaf_size", [4, 16, ordering.LEAF_SIZE])
def test_nested_dissection_is_a_permutation_with_a_correct_factor(leaf_size):
    order = ordering.nested_dissection(BAR_H, BAR_POINTS, leaf_size=leaf_size)
    m = BAR_H.shape[0]
    assert order.shape == (m,)
    assert np.array_equal(np.sort(order), np.arange(m))
    factor = LDLFactor(BAR_H, pre_order=order)
    lower = factor.lower + sp.eye(m)
    rebuilt = (lower @ sp.diags(factor.diag) @ lower.T).toarray()
    position = np.asarray(factor.position)
    dense = BAR_H.toarray()
    np.testing.assert_allclose(rebuilt[np.ix_(position, position)], dense, rtol=0, atol=1e-12 * abs(dense).max())
    # kept as given: unknown order[k] is eliminated k-th
    assert np.array_equal(position[order], np.arange(m))


def test_nested_dissection_separator_comes_after_both_halves():
    # a path graph along x: the first cut puts a single separator vertex last
    m = 200
    matrix = sp.diags([-np.ones(m - 1), 4 * np.ones(m), -np.ones(m - 1)], [-1, 0, 1], format="csr")
    points = np.column_stack([np.arange(m, dtype=float), np.zeros(m), np.zeros(m)])
    order = ordering.nested_dissection(matrix, points, leaf_size=8)
    assert np.array_equal(np.sort(order), np.arange(m))
    last = order[-1]
    left = set(order[:-1][np.asarray(order[:-1]) < last].tolist())
    right = set(order[:-1][np.asarray(order[:-1]) > last].tolist())
    assert len(left) + len(right) == m - 1 and abs(len(left) - len(right)) <= 1
    # the path's factor in this order has no fill beyond a tree: nnz(L) <= m - 1 + separators
    factor = LDLFactor(matrix, pre_order=order)
    assert factor.nnz < 2 * m


def two_bars():
    """Two bars apart (two components), the second bent the other way."""
    vertices, faces = shapes.bar(10, 2, 2)
    target = shapes.bend(vertices, 1.2)
    far = vertices + [0.0, 5.0, 0.0]
    return (np.vstack([vertices, far]), np.vstack([target, shapes.bend(vertices, -0.8) + [0.0, 5.0, 0.0]]),
            np.vstack([faces, faces + vertices.shape[0]]))


@pytest.mark.parametrize("system", ["reduced", "full"])
@pytest.mark.parametrize("name", ["sequential", "levels", pytest.param("cholmod", marks=needs_cholespy)])
def test_every_solver_gives_the_reference_frames(name, system):
    from warpmorph import ARAPMorph

    vertices, target, faces = two_bars()
    morph = ARAPMorph(vertices, target, faces, device="cpu", solver=name, consistent_rotations=False, system=system)
    assert morph.solver.name == name and morph.n_components == 2
    reference = ReferenceARAP(vertices, target, faces, system=system)
    scale = np.ptp(np.vstack([vertices, target]), axis=0).max()
    times = [-0.3, 0.0, 0.4, 1.0, 1.2]
    for t, frame in zip(times, morph.batch(times)):
        np.testing.assert_allclose(frame, reference(t), rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(morph(t), frame, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("m", [1, 2])
@pytest.mark.parametrize("name", SOLVER_NAMES)
def test_solvers_of_tiny_systems(name, m):
    matrix = sp.csc_matrix(2.0 * np.eye(m) + 0.5 * (np.ones((m, m)) - np.eye(m)))
    rhs = np.random.default_rng(m).standard_normal((m, 2, 3))
    got = solve_with(make(name, matrix, np.random.default_rng(0).uniform(size=(m, 3))), rhs)
    expected = np.linalg.solve(matrix.toarray(), rhs.reshape(m, 6)).reshape(m, 2, 3)
    np.testing.assert_allclose(got, expected, rtol=1e-14, atol=1e-14)


class TookTooLong(Exception):
    pass


def _raise_took_too_long(signum, frame):
    raise TookTooLong


@pytest.mark.parametrize("leaf_size", [0, -3])
def test_nested_dissection_with_a_bad_leaf_size_ends(leaf_size):
    matrix = sp.identity(5, format="csr")
    points = np.random.default_rng(0).uniform(size=(5, 3))
    previous = signal.signal(signal.SIGALRM, _raise_took_too_long)
    signal.setitimer(signal.ITIMER_REAL, 0.3)
    try:
        try:
            order = ordering.nested_dissection(matrix, points, leaf_size=leaf_size)
        except ValueError as exc:
            assert "leaf_size" in str(exc)
        else:
            assert np.array_equal(np.sort(order), np.arange(5))
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def test_a_two_thread_solver_shared_by_python_threads_solves_each_callers_system():
    from concurrent.futures import ThreadPoolExecutor

    matrix = block_diagonal_spd()
    solver = two_threads_always(SubtreeLDL(LDLFactor(matrix), threads=2))
    assert solver.threads == 2 or len(__import__("os").sched_getaffinity(0)) < 2
    rhs = [np.random.default_rng(s).standard_normal((120, 1 + s % 3, 3)) for s in range(24)]
    with ThreadPoolExecutor(6) as pool:
        got = list(pool.map(lambda b: solve_with(solver, b), rhs))
    for b, x in zip(rhs, got):
        assert np.array_equal(x, solve_with(SubtreeLDL(LDLFactor(matrix), threads=1), b))


@pytest.mark.parametrize("matrix", [BAR_H, RANDOM_H, block_diagonal_spd()], ids=["bar", "random", "forest"])
def test_mmd_order_without_factorising_is_the_factors_order(matrix):
    order = ordering.mmd_order(matrix)
    assert np.array_equal(order, np.argsort(LDLFactor(matrix).position))
    factor, name, fills = ordering.choose_factor(matrix, compare_from=0)
    assert factor.lower.nnz == min(f.nnz for f in fills if f.name == name)


def test_small_systems_take_minimum_degree_with_its_measured_fill():
    factor, name, fills = ordering.choose_factor(BAR_H)
    assert BAR_H.shape[0] < ordering.COMPARE_FROM and name == "mmd" and [f.name for f in fills] == ["mmd"]
    assert fills[0] == ordering.symbolic_fill(BAR_H, ordering.mmd_order(BAR_H), "mmd")
    assert factor.lower.nnz == fills[0].nnz


@pytest.mark.parametrize("matrix", [sp.diags([2.0, 3.0, 4.0, 5.0], format="csc"), sp.csc_matrix(np.array([[2.0]])),
                                    sp.csc_matrix(np.array([[2.0, 1.0], [1.0, 2.0]]))], ids=["diagonal", "one", "two"])
def test_tiny_and_diagonal_systems_choose_an_order_and_solve(matrix):
    factor, name, fills = ordering.choose_factor(matrix, compare_from=0)
    assert name in {f.name for f in fills}
    solver = two_threads_always(SubtreeLDL(factor, threads=2))
    rhs = np.random.default_rng(0).standard_normal((matrix.shape[0], 2, 3))
    expected = np.linalg.solve(matrix.toarray(), rhs.reshape(matrix.shape[0], 6)).reshape(rhs.shape)
    np.testing.assert_allclose(solve_with(solver, rhs), expected, rtol=1e-14, atol=0)


def test_threads_come_from_the_environment_and_bad_values_are_refused(monkeypatch):
    from warpmorph.solve import subtrees

    factor = LDLFactor(RANDOM_H)
    cpus = len(__import__("os").sched_getaffinity(0))
    monkeypatch.delenv(subtrees.THREADS_VARIABLE, raising=False)
    assert SubtreeLDL(factor).threads == min(2, cpus)
    monkeypatch.setenv(subtrees.THREADS_VARIABLE, "1")
    assert SubtreeLDL(factor).threads == 1
    monkeypatch.setenv(subtrees.THREADS_VARIABLE, "4")
    with pytest.raises(ValueError, match=subtrees.THREADS_VARIABLE):
        SubtreeLDL(factor)
    with pytest.raises(ValueError, match="1 or 2"):
        SubtreeLDL(factor, threads=3)
