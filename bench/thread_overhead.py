"""What the per-thread frame buffers cost a single-threaded frame (issue 10, item 1).

    python bench/thread_overhead.py [--repeats 2000]

On the horse (8431 vertices): the median time of ``ARAPMorph._buffers(1)``
(the thread-local lookup every frame makes), of a plain attribute read (what
one shared set of buffers would cost), and of a whole frame ``m(t, out=...)``;
then whole frames with the lookup replaced by a fixed buffer set, interleaved
with the real ones so that load on the machine hits both alike. Prints the
lookup's share of a frame.
"""

import argparse
import time

import numpy as np

import warpmorph as wm
from warpmorph.io import datasets


def median_time(fn, repeats):
    runs = np.empty(repeats)
    for i in range(repeats):
        start = time.perf_counter()
        fn()
        runs[i] = time.perf_counter() - start
    return float(np.median(runs))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2000)
    args = parser.parse_args()
    source, target, faces = datasets.horse_pair()
    morph = wm.ARAPMorph(source, target, faces, device="cpu")
    out = np.empty((morph.n_vertices, 3))
    morph(0.3, out=out)  # compile and make this thread's buffers

    fixed = morph._buffers(1)

    class Holder:
        buffers = fixed

    holder = Holder()
    lookup = median_time(lambda: morph._buffers(1), args.repeats)
    plain = median_time(lambda: holder.buffers, args.repeats)

    frame_runs, fixed_runs = [], []
    for _ in range(max(1, args.repeats // 20)):
        for record, patched in ((frame_runs, False), (fixed_runs, True)):
            if patched:
                morph._buffers = lambda k: fixed  # instance attribute shadows the method
            start = time.perf_counter()
            for _ in range(10):
                morph(0.3, out=out)
            record.append((time.perf_counter() - start) / 10)
            if patched:
                del morph._buffers
    frame = float(np.median(frame_runs))
    frame_fixed = float(np.median(fixed_runs))
    print(f"horse: {morph.n_vertices} vertices, {faces.shape[0]} faces, solver {morph.solver.name}")
    print(f"_buffers(1) (thread-local lookup): {lookup * 1e6:.3f} us")
    print(f"plain attribute read:              {plain * 1e6:.3f} us")
    print(f"whole frame m(t, out=):            {frame * 1e3:.4f} ms")
    print(f"whole frame, lookup bypassed:      {frame_fixed * 1e3:.4f} ms")
    print(f"lookup share of a frame: {(lookup - plain) / frame:.2e} (lookup alone {lookup / frame:.2e}); "
          f"frame ratio real/bypassed {frame / frame_fixed:.4f}")


if __name__ == "__main__":
    main()
