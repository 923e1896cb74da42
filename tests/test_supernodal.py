"""The supernodal solve (``solver="supernodal"``) against scipy's sparse solve,
on the CPU backend (the same native loops as on CUDA, one thread a block), and
the invariants of its supernode partition."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import warp as wp

from warpmorph import shapes
from warpmorph.reference import ReferenceARAP
from warpmorph.runtime import resolve_device
from warpmorph.solve import solvers
from warpmorph.solve.factor import LDLFactor
from warpmorph.solve.supernodal_gpu import SupernodalLDL, SupernodePlan, supernode_partition


def bar_system():
    vertices, faces = shapes.bar(12, 3, 3)
    reference = ReferenceARAP(vertices, shapes.bend(vertices, 1.1), faces, system="reduced")
    return sp.csc_matrix(reference.H_ff), vertices[reference.free]


def dense_spd(m=90, seed=4):
    """A dense SPD matrix: one chain of m columns, one supernode of several panels."""
    a = np.random.default_rng(seed).standard_normal((m, m))
    return sp.csc_matrix(a @ a.T + m * np.eye(m))


def random_spd(m=150, density=0.03, seed=3):
    rng = np.random.default_rng(seed)
    a = sp.random(m, m, density=density, random_state=rng, format="csr")
    a = a + a.T
    return sp.csc_matrix(a + sp.diags(np.asarray(abs(a).sum(axis=1)).ravel() + rng.uniform(0.5, 1.5, m)))


BAR_H, BAR_POINTS = bar_system()


def solve_with(solver, rhs):
    """x of ``H x = rhs`` ((m, k, 3), unknown order), through the solver's own row order."""
    position = np.asarray(solver.position)
    rows = np.empty_like(rhs)
    rows[position] = rhs
    array = wp.array(rows, dtype=wp.vec3d, device=solver.device)
    solver.solve(array)
    return array.numpy()[position]


def check(matrix, solver, k, seed=0):
    m = matrix.shape[0]
    rhs = np.random.default_rng(seed).standard_normal((m, k, 3))
    got = solve_with(solver, rhs)
    expected = spla.spsolve(matrix, rhs.reshape(m, 3 * k)).reshape(m, k, 3)
    assert np.linalg.norm(got - expected) <= 1e-10 * np.linalg.norm(expected)


@pytest.mark.parametrize("order", ["mmd", "nd"])
@pytest.mark.parametrize("k", [1, 3])
def test_bar_matches_spsolve(order, k):
    check(BAR_H, SupernodalLDL(BAR_H, "cpu", points=BAR_POINTS, order=order), k, seed=k)


@pytest.mark.parametrize("max_size", [1, 5, 40])
def test_dense_and_random_match_spsolve(max_size):
    dense = dense_spd()
    solver = SupernodalLDL(dense, "cpu", max_size=max_size)
    assert solver.largest_supernode == min(max_size, dense.shape[0])
    check(dense, solver, 2)
    check(random_spd(), SupernodalLDL(random_spd(), "cpu", max_size=max_size), 2, seed=1)


@pytest.mark.parametrize("m", [1, 2])
def test_tiny_systems(m):
    matrix = sp.csc_matrix(2.0 * np.eye(m) + 0.5 * (np.ones((m, m)) - np.eye(m)))
    check(matrix, SupernodalLDL(matrix, "cpu"), 2)


def test_partition_invariants():
    factor = LDLFactor(BAR_H)
    lower = factor.lower
    starts = supernode_partition(lower, max_size=6, min_density=0.5)
    size = np.diff(starts)
    assert starts[0] == 0 and starts[-1] == lower.shape[0] and (size >= 1).all() and (size <= 6).all()
    piece = np.repeat(np.arange(size.size), size)
    cols = np.repeat(np.arange(lower.shape[0]), np.diff(lower.indptr))
    inside = piece[lower.indices] == piece[cols]
    filled = np.bincount(piece[cols[inside]], minlength=size.size)
    assert (filled[size > 1] >= 0.5 * (size * (size - 1) / 2)[size > 1]).all()
    # every entry outside the triangles couples a row to a supernode of a lower level
    plan = SupernodePlan(lower, max_size=6)
    level_of_col = np.empty(lower.shape[0], dtype=np.int64)
    level_of_col[plan.level_rows] = np.repeat(plan.level_of, plan.size)
    outside = plan.outside[1].tocoo()
    assert (level_of_col[outside.col] < level_of_col[outside.row]).all()
    assert outside.nnz + int(filled.sum()) == lower.nnz


def test_auto_order_and_make_solver():
    solver = solvers.make_solver("supernodal", BAR_H, resolve_device("cpu"), points=BAR_POINTS)
    assert solver.name == "supernodal" and set(solver.order_costs) == {"mmd", "nd"}
    assert solver.order == min(solver.order_costs, key=lambda name: solver.order_costs[name][0])
    assert SupernodalLDL(BAR_H, "cpu").order == "mmd"  # no positions: no nested dissection
    with pytest.raises(ValueError, match="points"):
        SupernodalLDL(BAR_H, "cpu", order="nd")
    with pytest.raises(ValueError, match="order"):
        SupernodalLDL(BAR_H, "cpu", order="metis")


def test_morph_with_the_supernodal_solver_gives_the_reference_frames():
    from warpmorph import ARAPMorph

    vertices, faces = shapes.bar(8, 2, 2)
    target = shapes.bend(vertices, 1.0)
    morph = ARAPMorph(vertices, target, faces, device="cpu", solver="supernodal", consistent_rotations=False)
    reference = ReferenceARAP(vertices, target, faces)
    scale = np.ptp(np.vstack([vertices, target]), axis=0).max()
    times = [-0.2, 0.3, 1.0]
    for t, frame in zip(times, morph.batch(times)):
        np.testing.assert_allclose(frame, reference(t), rtol=0, atol=1e-9 * scale)
