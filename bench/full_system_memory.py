"""Peak memory and factor size of the full (n + f) system against the reduced
one, on bent bars, to say what the full system would need at 1M faces.

    python bench/full_system_memory.py     # writes bench/results/full_system_memory.md

Each case runs in its own process, so each peak is its own.
"""

import json
import pathlib
import subprocess
import sys

CASE = r"""
import json, sys, time, resource
sys.path.insert(0, "bench")
import meshes, warpmorph as wm
name, V, T, F = meshes.bent_bar(int(sys.argv[1]))
start = time.perf_counter()
m = wm.ARAPMorph(V, T, F, device="cpu", system=sys.argv[2])
setup = time.perf_counter() - start
m(0.5)
print(json.dumps({"mesh": name, "faces": int(F.shape[0]), "system": sys.argv[2], "setup_s": setup,
                  "unknowns": int(m.solver.size), "factor_nnz": int(m.solver.factor_nnz),
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def main():
    rows = []
    for faces in (50_000, 100_000, 200_000):
        for system in ("reduced", "full"):
            out = subprocess.run([sys.executable, "-c", CASE, str(faces), system], capture_output=True, text=True,
                                 check=True)
            rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(rows[-1], flush=True)
    lines = ["# Full vs reduced system: memory", "",
             "`python bench/full_system_memory.py`, 2-core CPU (Intel Xeon), Warp CPU backend. Peak resident "
             "memory of a process that builds the morph and makes one frame.", "",
             "| mesh | system | unknowns | factor nnz (L) | set-up s | peak RSS MiB |", "|---|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['mesh']} | {r['system']} | {r['unknowns']} | {r['factor_nnz']} | {r['setup_s']:.2f} "
                     f"| {r['peak_rss_mb']:.0f} |")
    path = pathlib.Path("bench/results/full_system_memory.md")
    path.write_text("\n".join(lines) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
