"""Where a refined frame's time goes on the CPU: each native pass of ``kernels/shells_cpu.py`` and the
preconditioner's solve, timed alone (ms, medians of interleaved rounds in one process) on the meshes of
``shells_quality.cost_cases``, on one thread, on two with a thread made per phase, and on two with the
process's helper thread (``warpmorph.solve.worker``, the default).

A frame at the defaults (K = 2 steps, of 7 and then 2 CG iterations: ``shells.CG_ITERATIONS``) runs 9
solves, 9 products, 9 directions, 2 full passes over the terms (3 where the first step is dropped: the
trial's are the next step's where it is taken) and one for the energy only, and 3 or 4 volume passes.
(Until the third session of 2026-12-15: 3 steps of 3, 3 full passes, bench/results/shells_passes.md.)

    python bench/shells_passes.py            # every cost case
    python bench/shells_passes.py --case 0   # the face scan only
"""

import argparse
import sys
import time

import numpy as np
import shells_quality as q
import warp as wp
from warpmorph.kernels import shells_cpu

from warpmorph.solve import worker
from warpmorph.solve.subtrees import pthread_addresses


def passes(refined, threads, helper=False):
    """name -> a function running that pass once at the frame's last positions (``helper``: the second half
    on the process's helper thread, else on a thread made per phase)."""
    r = refined._refiner
    b, d = r._buffers(1), r.device
    create, join = pthread_addresses()
    th = [wp.uint64(create), wp.uint64(join), wp.uint64(worker.address() if helper else 0)]
    times = wp.array([0.37], dtype=wp.float64, device=d)
    terms_in = [times, b.x, r._edges, r._l0, r._l1, r._edge_sqrt_weight, r._hinge, r._theta0, r._theta1,
                r._hinge_sqrt_weight, r._vertex_free, r._row_of_free, int(r.has_volume), b.volume_residual,
                b.volume_grad, b.recompute]
    terms_out = [b.block_half0, b.block_half1, b.block, b.block_trace, b.edge_grad, b.hinge_grad, b.half0, b.half1,
                 b.trial_energy, b.residual, b.rhs, b.solver_residual, b.step]
    p = b.p.numpy()

    def terms(full):
        wp.launch(shells_cpu.terms_kernel, dim=1, inputs=terms_in + [full, 0, threads, threads] + th,
                  outputs=terms_out, device=d)

    def product():
        b.p.assign(p)  # the product's update changes the CG vectors: the same input each time
        wp.launch(shells_cpu.product_kernel, dim=1,
                  inputs=[r._edges, b.edge_grad, r._hinge_rows, b.hinge_grad, r._vertex_free, b.p, r._h_offsets,
                          r._h_columns, r._h_values, b.damping, b.rz, r._row_of_free, r._free_vertex, b.x,
                          int(r.has_volume), b.volume_grad, 0, threads, threads] + th,
                  outputs=[b.half0, b.half1, b.q, b.step, b.residual, b.rhs, b.solver_residual, b.trial], device=d)

    def direction():
        wp.launch(shells_cpu.direction_kernel, dim=1,
                  inputs=[b.solver_residual, b.rhs, r._row_of_free, 0, wp.float64(0.0), b.residual, b.block,
                          b.block_trace, r._h_diagonal, wp.float64(r._h_trace), b.damping, threads, threads] + th,
                  outputs=[b.rz, b.p, b.block_inverse], device=d)

    def volume():
        wp.launch(shells_cpu.volume_kernel, dim=1,
                  inputs=[times, b.x, r._triangles, r._loop_offsets, r._loop_vertices, r._vertex_loop,
                          r._free_vertex, wp.float64(r.volume_scale), wp.float64(r.v0), wp.float64(r.v1),
                          b.recompute, threads, threads] + th,
                  outputs=[b.apex, b.volume_half0, b.volume_half1, b.volume_residual, b.volume_grad], device=d)

    out = {"terms": lambda: terms(1), "energy only": lambda: terms(0), "product": product, "direction": direction}
    if r.has_volume:
        out["volume"] = volume
    return out


MODES = ((1, False), (2, False), (2, True))  # threads, helper


def table(cases, rounds=9, repeats=5):
    names = ("terms", "energy only", "product", "direction", "volume")
    lines = ["| mesh | vertices | edges / hinges | " + " | ".join(f"{k}, 1 / 2 / 2 helper" for k in names)
             + " | solve |", "|---|---:|---:|" + "---:|" * 6]
    for name, load in cases:
        src, tgt, faces = load()
        refined = q.build(src, tgt, faces, refine="shells")
        refined(0.37)
        r = refined._refiner
        runs = {}
        for _ in range(rounds):
            for threads, helper in MODES:
                for key, run in passes(refined, threads, helper).items():
                    runs.setdefault((key, threads, helper), []).append(_median(run, repeats))
            buffer = r._buffers(1).solve
            runs.setdefault(("solve", 1, False), []).append(_median(lambda: r.solver.solve(buffer), repeats))

        def ms(key, threads, helper):
            value = runs.get((key, threads, helper))
            return "-" if value is None else f"{1e3 * float(np.median(value)):.2f}"

        cells = [" / ".join(ms(k, *mode) for mode in MODES) for k in names]
        lines.append(f"| {name} | {src.shape[0]} | {r.n_edges} / {r.n_hinges} | " + " | ".join(cells)
                     + f" | {ms('solve', 1, False)} |")
        print(lines[-1], flush=True)
    return "\n".join(lines)


def _median(run, repeats):
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        seconds.append(time.perf_counter() - start)
    return float(np.median(seconds))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", type=int, help="one of shells_quality.cost_cases() by index")
    args = parser.parse_args()
    cases = q.cost_cases()
    if args.case is not None:
        cases = [cases[args.case]]
    print(table(cases))


if __name__ == "__main__":
    sys.exit(main())
