"""Tables and plots of bench/run.py's results (also usable on a saved results.json:
``python bench/report.py bench/results/cpu/results.json``)."""

import json
import pathlib
import sys

MS = 1e3


def _ms(x):
    return "—" if x is None else f"{x * MS:.2f}"


def one_line(name, entry):
    w = entry["warp"]
    ref = entry.get("reference")
    text = (f"{name:>18}: setup {w['setup_total']:.2f} s, frame {_ms(w['frame']['whole'])} ms "
            f"(solve {_ms(w['frame']['solve'])})")
    if ref:
        text += f", reference frame {_ms(ref['frame']['whole'])} ms"
    if "cg" in w:
        text += f", CG frame {_ms(w['cg']['frame'])} ms ({w['cg']['iterations']:.0f} iterations)"
    return text


def _targets(results):
    """The speed targets of issue 3, checked on the meshes nearest 100k vertices."""
    lines = []
    for name, e in results["meshes"].items():
        w, ref = e["warp"], e.get("reference")
        if not 60_000 <= w["vertices"] <= 180_000:
            continue
        frame, solve = w["frame"]["whole"], w["frame"]["solve"]
        lines.append(f"- **{name}** ({w['vertices']} vertices):")
        if ref:
            ratio = ref["frame"]["whole"] / frame
            lines.append(f"  - frame vs numpy reference frame: {ratio:.1f}x faster (target >= 20x)")
        lines.append(f"  - frame / back-substitution alone: {frame / solve:.2f} (target <= 1.5)")
        b64 = w["batch_per_frame"].get("64")
        if b64:
            lines.append(f"  - batch(64) per frame / single frame: {b64 / frame:.2f} (target <= 0.5)")
        lines.append(f"  - constructor: {w['setup_total']:.2f} s (target < 3 s)")
    return lines


def markdown(results):
    m = results["machine"]
    out = [
        f"# Benchmark: {m['device']} ({m['device_name']})",
        "",
        f"CPU: {m['cpu']}, {m['cores']} cores; Warp {m['warp']}, numpy {m['numpy']}, scipy {m['scipy']}, "
        f"Python {m['python']}; {m['date']}. Times are medians after a warm-up, in milliseconds unless "
        f"marked; the device is synchronised around every stage. Measured copy bandwidth: "
        f"{results['copy_bandwidth_gb_s']:.1f} GB/s.",
        "",
        "## Speed targets",
        "",
        *(_targets(results) or ["(no mesh near 100k vertices in this run)"]),
        "",
        "## Setup (seconds): Warp path | numpy reference",
        "",
        "| mesh | faces | fits | polar | branches | build H | factorize | total | ref fits | ref polar "
        "| ref build H | ref factorize | ref total |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, e in results["meshes"].items():
        w, ref = e["warp"], e.get("reference")
        s = w["setup"]
        row = [name, w["faces"], *(f"{s.get(k, 0):.3f}" for k in ("fits", "polar", "rotation_branches",
                                                                  "build_H", "factorize")),
               f"{w['setup_total']:.2f}"]
        if ref:
            rs = ref["setup"]
            row += [f"{rs[k]:.3f}" for k in ("fits", "polar", "build_H", "factorize")] + [f"{ref['setup_total']:.2f}"]
        else:
            row += ["—"] * 5
        out.append("| " + " | ".join(str(x) for x in row) + " |")
    out += [
        "",
        "## One frame (ms): Warp path | numpy reference",
        "",
        "`A(t)` is the per-face kernel (A_j(t) applied to each face's coefficient rows), `g(t)` the gather, "
        "`to host` the GPU-to-host copy of g, `solve` the back-substitution (Warp kernel over the LDL^T factor, "
        "on the CPU); `SuperLU solve` is scipy's own solve with the same factor, for comparison.",
        "",
        "| mesh | vertices | factor nnz | A(t) | g(t) | to host | solve | scatter | frame | frames/s "
        "| SuperLU solve | ref A(t) | ref g(t) | ref solve | ref frame | speed-up |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, e in results["meshes"].items():
        w, ref = e["warp"], e.get("reference")
        f = w["frame"]
        row = [name, w["vertices"], w["factor_nnz"], *(_ms(f.get(k, 0.0)) for k in ("face_rhs", "gather", "to_host",
                                                                                   "solve", "scatter", "whole")),
               f"{1 / f['whole']:.1f}", _ms(w["solve_superlu"])]
        if ref:
            rf = ref["frame"]
            row += [_ms(rf[k]) for k in ("face_rhs", "gather", "solve", "whole")]
            row += [f"{rf['whole'] / f['whole']:.1f}x"]
        else:
            row += ["—"] * 5
        out.append("| " + " | ".join(str(x) for x in row) + " |")
    out += [
        "",
        "## batch (ms per frame) and memory",
        "",
        "Peak resident memory is the growth of this process's high-water mark during the constructor, "
        "and during repeated frames above the resident size before them (MiB).",
        "",
        "| mesh | single frame | batch 64 | batch 1024 | setup peak RSS | frame extra RSS | GPU pool high | ref setup peak RSS |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, e in results["meshes"].items():
        w, ref = e["warp"], e.get("reference")
        b = w["batch_per_frame"]
        gpu = w.get("gpu_pool_high_mb")
        out.append("| " + " | ".join(str(x) for x in [
            name, _ms(w["frame"]["whole"]), _ms(b.get("64")), _ms(b.get("1024")),
            f"{w['setup_peak_rss_mb']:.0f}", f"{w['frame_peak_rss_extra_mb']:.0f}",
            "—" if gpu is None else f"{gpu:.0f}", f"{ref['setup_peak_rss_mb']:.0f}" if ref else "—"]) + " |")
    out += [
        "",
        "## Per-face kernels against the bandwidth floor",
        "",
        "Fraction = (bytes the kernel must read and write once / measured copy bandwidth) / measured time.",
        "",
        "| mesh | fits | polar | A(t) | g(t) |",
        "|---|---:|---:|---:|---:|",
    ]
    for name, e in results["meshes"].items():
        bw = e["warp"]["bandwidth_fraction"]
        out.append("| " + " | ".join([name] + [f"{bw.get(k, float('nan')):.2f}"
                                               for k in ("fits", "polar", "face_rhs", "gather")]) + " |")
    if any("cg" in e["warp"] for e in results["meshes"].values()):
        out += ["", "## GPU-resident alternative: conjugate gradients on the device", "",
                "Jacobi-preconditioned CG (warp.optim.linear.cg) on the kernels' device, warm-started from the "
                "frame at t - 0.01, to the relative residual shown; the error is the largest vertex difference "
                "from the direct solve (in the mesh's length unit).", "",
                "| mesh | direct (host solve) frame | CG frame | CG iterations | tolerance | max error vs direct |",
                "|---|---:|---:|---:|---:|---:|"]
        for name, e in results["meshes"].items():
            cg = e["warp"].get("cg")
            if cg:
                out.append(f"| {name} | {_ms(e['warp']['frame']['whole'])} | {_ms(cg['frame'])} | "
                           f"{cg['iterations']} | {cg['tolerance']:.0e} | {cg['max_error']:.1e} |")
    return "\n".join(out) + "\n"


def plot(results, path):
    """Log-log plot of time against faces; skipped (with a note) without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed: no plot (python bench/report.py results.json makes it later)")
        return
    series = {
        "Warp frame": lambda e: e["warp"]["frame"]["whole"],
        "Warp A(t) kernel": lambda e: e["warp"]["frame"]["face_rhs"],
        "Warp g(t) gather": lambda e: e["warp"]["frame"]["gather"],
        "solve (LDL^T kernel)": lambda e: e["warp"]["frame"]["solve"],
        "Warp setup": lambda e: e["warp"]["setup_total"],
        "reference frame": lambda e: e["reference"]["frame"]["whole"] if "reference" in e else None,
        "reference setup": lambda e: e["reference"]["setup_total"] if "reference" in e else None,
    }
    fig, ax = plt.subplots(figsize=(7, 5))
    for family, marker in (("bar", "o"), ("icosphere", "s")):
        entries = sorted((e["warp"]["faces"], e) for n, e in results["meshes"].items() if n.startswith(family))
        for (label, get), color in zip(series.items(), plt.rcParams["axes.prop_cycle"].by_key()["color"]):
            pts = [(f, get(e)) for f, e in entries if get(e) is not None]
            if pts:
                xs, ys = zip(*pts)
                ax.loglog(xs, ys, marker=marker, color=color, linestyle="-" if family == "bar" else "--",
                          label=f"{label} ({family})" if family == "bar" else None)
    ax.set_xlabel("faces")
    ax.set_ylabel("seconds")
    m = results["machine"]
    ax.set_title(f"warpmorph on {m['device_name']} (solid: bars, dashed: icospheres)", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    src = pathlib.Path(sys.argv[1])
    data = json.loads(src.read_text())
    (src.parent / "results.md").write_text(markdown(data))
    plot(data, src.parent / "time-vs-faces.png")
