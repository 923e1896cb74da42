"""``warpmorph info``: checks of two meshes and their quality numbers (edge-length error, volume) at one t."""

import warnings

from ..errors import InvertedFacesWarning
from . import stops
from .build import load_kernels
from .options import arap_options
from .stops import print_line


def _pct(x):
    return f"{100 * x:.3g} %"


def _listing(indices, limit=10):
    if len(indices) == 0:
        return "none"
    shown = ", ".join(str(int(j)) for j in indices[:limit])
    return f"{len(indices)}, first: {shown}" + (" ..." if len(indices) > limit else "")


def cmd_info(args):
    """``warpmorph info``: checks and quality numbers."""
    import numpy as np

    from ..arap import ARAPMorph
    from ..io.meshes import load_pair
    from ..mesh_checks import degenerate_faces
    from ..quality import boundary_edges, capped_volume, frame_quality, hole_count, is_closed
    from ..setup.topology import face_components

    path_a, path_b = args.meshes
    from ..io.seams import find_seams

    # degenerate faces are reported here
    src, tgt, faces = load_pair(path_a, path_b, allow_degenerate=True, weld=args.weld)
    t = args.t
    print_line(f"source:      {path_a}")
    print_line(f"target:      {path_b}")
    print_line("conform:     yes (same faces, same vertex order)")
    print_line(f"vertices:    {src.shape[0]}")
    print_line(f"faces:       {faces.shape[0]}")
    _, n_components = face_components(faces, src.shape[0])
    print_line(f"components:  {n_components}")
    seams = find_seams(src, faces)
    if seams.count:
        print_line(f"seams:       {seams.count} vertices at the place of another vertex that no face joins "
                   f"({seams.welded_pieces} component{'s' * (seams.welded_pieces != 1)} once welded: --weld)")
    else:
        print_line("seams:       none" + (" (welded)" if args.weld else ""))
    end_volumes = [capped_volume(p, faces) for p in (src, tgt)]
    has_volume = end_volumes[0] is not None
    if is_closed(faces):
        print_line("closed:      yes")
    elif has_volume:
        holes = hole_count(faces)
        print_line(f"closed:      no, {holes} hole{'s' * (holes != 1)} ({len(boundary_edges(faces))} boundary edges); "
                   f"volumes below cap each hole with a fan from the mean of its boundary vertices")
    else:
        print_line("closed:      no (inconsistent orientation or non-manifold edges: no enclosed volume)")
    degenerate = 0
    for name, pts in (("source", src), ("target", tgt)):
        bad = degenerate_faces(pts, faces)
        degenerate += bad.size
        print_line(f"degenerate faces ({name}): {_listing(bad)}")

    arap = None
    arap_note = None
    if not degenerate:
        load_kernels(args)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", InvertedFacesWarning)
            arap = ARAPMorph(src, tgt, faces, **arap_options(args))
        stops.check()
    else:
        arap_note = "ARAP cannot morph zero-area or collinear faces"
    if arap is not None:
        inv = arap.inverted_faces
        print_line(f"inverted faces (det < 0 from source to target): {_listing(inv) if inv.size else 0}")
        folded, robust = arap.folded_faces, arap.robust_faces
        print_line(f"folded faces (folded over between source and target): {_listing(folded) if folded.size else 0}")
        print_line(f"robust faces (folded or stretched: transform blended linearly): "
                   f"{_listing(robust) if robust.size else 0}")
        thin = np.flatnonzero(arap.face_weight < 1.0)
        print_line(f"faces partly measured on their edges (frames too thin for the seed's term): "
                   f"{_listing(thin) if thin.size else 0}")
        angles = arap.rotation_angles
        j = int(np.argmax(angles))
        print_line(f"largest per-face rotation: {np.degrees(angles[j]):.1f} deg ({angles[j]:.3f} rad) at face {j}; "
                   f"median {np.degrees(np.median(angles)):.1f} deg")
    else:
        print_line("inverted faces, rotations: not available (ARAP cannot be built)")

    rows = [("linear", (1.0 - t) * src + t * tgt)]  # LinearMorph's frame; it would refuse degenerate faces
    if arap is not None:
        rows.append(("arap", arap(t)))
    print_line()
    print_line(f"quality at t = {t:g}: edge length error |l - L| / L against blended rest lengths "
               f"L = (1-t) l0 + t l1" + (", enclosed volume" if has_volume else ""))
    header = f"  {'method':<8}{'mean':>12}{'p99':>12}{'max':>12}"
    if has_volume:
        header += f"{'volume':>14}{'vs blend':>10}"
    print_line(header)
    blend_volume = None
    if has_volume:
        blend_volume = (1.0 - t) * end_volumes[0] + t * end_volumes[1]
    notes = []
    for name, frame in rows:
        try:
            q = frame_quality(frame, src, tgt, faces, t)
        except ValueError as exc:  # e.g. an edge of zero length in both meshes
            print_line(f"  {name:<8}{'n/a':>12}{'n/a':>12}{'n/a':>12}")
            notes.append(f"{name}: {exc}")
            continue
        stats = q["edge_error"]
        line = f"  {name:<8}{_pct(stats.mean):>12}{_pct(stats.p99):>12}{_pct(stats.max):>12}"
        if has_volume and q["volume"] is not None:
            change = (q["volume"] - blend_volume) / abs(blend_volume) if blend_volume else float("nan")
            line += f"{q['volume']:>14.6g}{100 * change:>+9.2f}%"
        print_line(line)
    if has_volume:
        print_line(f"  (volume: source {end_volumes[0]:.6g}, target {end_volumes[1]:.6g}, "
                   f"blend {blend_volume:.6g}; cubic units of the files)")
    for note in notes:
        print_line(f"  n/a: {note}")
    if arap is None:
        print_line(f"  arap: skipped, {arap_note}")
    return 0
