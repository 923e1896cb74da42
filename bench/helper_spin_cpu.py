"""The helper's yielding spin: CPU a horse frame costs when frames come 16 ms apart (a 60 fps caller),
and the back-to-back frame, with the spin kept by how far apart frames start (the default) or always on.

    python bench/helper_spin_cpu.py
"""
import time

import numpy as np

import warpmorph as wm
from warpmorph.io import datasets
from warpmorph.solve import worker

src, tgt, faces = datasets.horse_pair("gallop-0001", "gallop-0012")
m = wm.ARAPMorph(src, tgt, faces)
out = np.empty_like(src)
for _ in range(50): m(0.37, out=out)
res = {"adaptive": [], "always": []}
spaced = {"adaptive": [], "always": []}
gap = worker.YIELD_GAP
for r in range(4):
    for mode in ("adaptive", "always"):
        worker.YIELD_GAP = gap if mode == "adaptive" else 1e9
        for _ in range(6): m(0.37, out=out)
        ts = []
        for _ in range(100):
            s = time.perf_counter(); m(0.37, out=out); ts.append(time.perf_counter() - s)
        res[mode].append(np.median(ts) * 1e3)
        c0, w0 = time.process_time(), time.perf_counter()
        for _ in range(40):
            m(0.37, out=out); time.sleep(0.016)
        spaced[mode].append((time.process_time() - c0) / 40 * 1e3)
print("back-to-back frame ms (median per block):", {k: [round(x, 3) for x in v] for k, v in res.items()})
print("spaced 16 ms: process CPU ms per frame:", {k: [round(x, 2) for x in v] for k, v in spaced.items()})
