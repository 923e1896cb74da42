"""The CPU's native frame loops against the per-thread Warp kernels (what CUDA
runs), side by side in one process.

    python bench/cpu_frame_loops.py [--meshes bar,face] [--frames 1,16] [--repeats 11]

For each mesh and number of frames k (times spread over [0.05, 0.95]): the
median thread CPU time (``time.thread_time``: being descheduled on a busy
machine does not count) of face_rhs_kernel + gather_rhs_kernel against the
native face loop that adds each share to its row, the native gather alone (the
path for times outside [0, 1]) and the scatter, interleaved; in ns a face and
frame. Also the largest difference of each native result from the per-thread
one, relative to the largest value. See bench/NOTES.md, "Per-face shares and
gather on the CPU".
"""

import argparse
import pathlib
import sys

import numpy as np
import warp as wp

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from solve_vs_cholmod import load_case  # noqa: E402
from timing import interleaved_thread_medians  # noqa: E402
from warpmorph.kernels import frame as frame_kernels  # noqa: E402

import warpmorph as wm  # noqa: E402
from warpmorph.frame import stages as frame_stages  # noqa: E402


def bench(morph, k, repeats):
    faces, plan, cpu = morph._faces, morph._plan, morph.device
    f, n = faces.coef.shape[0], morph.n_vertices
    buffers = frame_stages.FrameBuffers(k, f, morph._rows, morph._n_free, n, cpu)
    buffers.times_host.numpy()[:] = np.linspace(0.05, 0.95, k) if k > 1 else 0.37
    contrib = buffers.shares()
    rhs_warp, rhs_gather = wp.empty_like(buffers.rhs), wp.empty_like(buffers.rhs)
    points_warp, points_native = (wp.empty((k, n), dtype=wp.vec3d, device=cpu) for _ in range(2))
    gather_inputs = [buffers.times, contrib, plan.slot_offsets, plan.slots, plan.anchor_rhs_source,
                     plan.anchor_rhs_target]
    scatter_inputs = [buffers.times, rhs_warp, plan.solution_row, morph._source_dev, morph._target_dev,
                      wp.float64(morph._scale), wp.vec3d(*morph._offset)]
    fns = {
        "warp_face_rhs": lambda: wp.launch(frame_kernels.face_rhs_kernel, dim=(f, k),
                                           inputs=[buffers.times, faces.axis, faces.angle, faces.coef,
                                                   faces.stretched_coef, faces.stretch_basis, faces.stretch_values,
                                                   faces.linear_blend],
                                           outputs=[contrib], device=cpu),
        "warp_gather": lambda: wp.launch(frame_kernels.gather_rhs_kernel, dim=(buffers.rhs.shape[0], k),
                                         inputs=gather_inputs, outputs=[rhs_warp], device=cpu),
        "native_face_rhs_and_gather": lambda: frame_stages.face_rhs(faces, plan, buffers, cpu),
        "native_gather": lambda: wp.launch(frame_kernels.cpu_gather_rhs_kernel, dim=1, inputs=gather_inputs,
                                           outputs=[rhs_gather], device=cpu),
        "warp_scatter": lambda: wp.launch(frame_kernels.scatter_solution_kernel, dim=(n, k), inputs=scatter_inputs,
                                          outputs=[points_warp], device=cpu),
        "native_scatter": lambda: wp.launch(frame_kernels.cpu_scatter_solution_kernel, dim=1,
                                            inputs=scatter_inputs + [1, wp.uint64(0), wp.uint64(0), wp.uint64(0), buffers.times,
                                                                     rhs_warp],
                                            outputs=[points_native, points_native], device=cpu),
    }
    seconds = interleaved_thread_medians(fns, repeats)
    expected = rhs_warp.numpy()
    scale = np.abs(expected).max()
    differences = {
        "native_face_rhs_and_gather": float(np.abs(buffers.rhs.numpy() - expected).max() / scale),
        "native_gather": float(np.abs(rhs_gather.numpy() - expected).max() / scale),
        "native_scatter": float(np.abs(points_native.numpy() - points_warp.numpy()).max()
                                / np.abs(points_warp.numpy()).max()),
    }
    return {name: 1e9 * s / (f * k) for name, s in seconds.items()}, differences


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--meshes", default="bar,face")
    parser.add_argument("--frames", default="1,16")
    parser.add_argument("--repeats", type=int, default=11)
    args = parser.parse_args(argv)
    for mesh in args.meshes.split(","):
        name, V, T, F = load_case(mesh)
        morph = wm.ARAPMorph(V, T, F, device="cpu")
        for k in (int(x) for x in args.frames.split(",")):
            ns, differences = bench(morph, k, args.repeats)
            print(f"{name} ({F.shape[0]} faces), k = {k}, ns a face and frame:",
                  ", ".join(f"{key} {value:.1f}" for key, value in ns.items()))
            print("  relative difference from the per-thread kernels:",
                  ", ".join(f"{key} {value:.1e}" for key, value in differences.items()), flush=True)


if __name__ == "__main__":
    main()
