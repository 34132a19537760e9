"""Face sets + occlusion marks at scale (issue 2's target: ~400k triangles,
600 directions, <= 30 s wall on 2 cores, < 4 GB).

Usage::

    python bench/bench_facesets.py [--faces 400000] [--directions 600] [--workers 2]
                                   [--scaling 50000,100000,200000,400000]

The mesh is the shared Stanford bunny (holes and all), Loop-subdivided past
the target and decimated back to it (fast-simplification), so it has the
target's triangle count and an irregular, scanned-looking tessellation.

In the same process it also times, on a few of the sampled directions:

- ``pairwise``: the same face sets marked by the all-overlapping-pairs grid
  (:func:`segment.occlusion.overlapped_faces`) instead of winding numbers,
  and checks that both give identical marks;
- ``bruteforce``: the all-pairs separating-axis test, timed on a sample of
  pairs and extrapolated to the whole front set of one direction.

``--scaling`` also runs a short sweep over mesh sizes (seconds per
direction, 2 workers) and writes ``bench/out/facesets-scaling.png``.
Prints JSON; peak memory from ru_maxrss.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from pipeline.meshio import load_mesh
from segment.directions import DirectionOptions
from segment.facesets import FaceSetOptions, compute_face_sets, direction_face_sets
from segment.geometry import face_graph, face_neighbours, face_normals_areas
from segment.occlusion import occlusion_marks

HERE = os.path.dirname(__file__)


def bunny_mesh(target: int) -> tuple[np.ndarray, np.ndarray]:
    """The bunny with about ``target`` triangles: Loop-subdivided past the
    target (smooth, so no coplanar patches for decimation to collapse), then
    decimated back to it."""
    import trimesh

    m = load_mesh(os.path.join(HERE, "..", "tests", "data", "stanford-bunny.obj"))
    V, F = m.V_unit, m.F
    while len(F) < target:
        V, F = trimesh.remesh.subdivide_loop(V, F, iterations=1)
    V, F = np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64)
    if len(F) > 1.02 * target:
        import fast_simplification

        V, F = fast_simplification.simplify(V, F.astype(np.int32), target_reduction=1.0 - target / len(F))
        V, F = np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64)
        _, A = face_normals_areas(V, F)
        F = F[A > 1e-14]  # as the loader would
    return V, F


def brute_pairs_time(V, F, d, limit=3000):
    """All-pairs SAT on a random sample, extrapolated quadratically to the
    whole front set of direction d (seconds)."""
    from segment.occlusion import project_triangles, triangles_overlap

    N, _ = face_normals_areas(V, F)
    front = np.flatnonzero(N @ d >= 0)
    sub = np.random.default_rng(0).choice(front, size=min(limit, len(front)), replace=False)
    T, _ = project_triangles(V, F[sub], d)
    triangles_overlap(T, 0, 1, 1e-14)  # compile
    t = time.perf_counter()
    k = len(sub)
    for i in range(k):
        for j in range(i + 1, min(k, i + 1 + 200)):
            triangles_overlap(T, i, j, 1e-14)
    dt = time.perf_counter() - t
    pairs_done = sum(min(200, k - i - 1) for i in range(k))
    return dt / pairs_done * (len(front) * (len(front) - 1) / 2)


def compare_marking(V, F, dirs):
    """Per direction: face sets with winding marks vs re-marking the same sets
    pairwise (one core each); returns medians and the number of mismatches."""
    N, A = face_normals_areas(V, F)
    g = face_graph(F)
    nbr = face_neighbours(F, g)
    direction_face_sets(V, F, N, A, g, dirs[0], 0.05, nbr=nbr)  # compile
    t_wind, t_pair, t_sets, mismatch, nsets = [], [], [], 0, 0
    for d in dirs:
        t = time.perf_counter()
        r = direction_face_sets(V, F, N, A, g, d, 0.05, nbr=nbr)
        t_wind.append(time.perf_counter() - t)
        t = time.perf_counter()
        direction_face_sets(V, F, N, A, g, d, 0.05, marks=False, nbr=nbr)
        t_sets.append(time.perf_counter() - t)
        t = time.perf_counter()
        for j in range(r.n_sets):
            fs = r.members[r.indptr[j] : r.indptr[j + 1]]
            mk = occlusion_marks(V, F[fs], N[fs], d, method="pairwise")
            mismatch += int((mk != r.marked[r.indptr[j] : r.indptr[j + 1]]).sum())
        t_pair.append(time.perf_counter() - t)
        nsets += r.n_sets
    return {
        "directions": len(dirs),
        "sets_per_direction": nsets / len(dirs),
        "winding_total_s_per_direction_median": float(np.median(t_wind)),
        "sets_without_marks_s_per_direction_median": float(np.median(t_sets)),
        "pairwise_marks_only_s_per_direction_median": float(np.median(t_pair)),
        "marks_speedup_winding_vs_pairwise": float(
            np.median(t_pair) / max(1e-9, np.median(t_wind) - np.median(t_sets))
        ),
        "mark_mismatches": mismatch,
    }


def scaling(sizes, directions, workers):
    rows = []
    for n in sizes:
        V, F = bunny_mesh(n)
        t = time.perf_counter()
        compute_face_sets(V, F, FaceSetOptions(sampling=DirectionOptions(budget=directions), workers=workers))
        dt = time.perf_counter() - t
        rows.append({"faces": len(F), "s_per_direction": dt / directions})
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        os.makedirs(os.path.join(HERE, "out"), exist_ok=True)
        fig, ax = plt.subplots(figsize=(5, 3.5))
        x = [r["faces"] / 1e3 for r in rows]
        y = [1e3 * r["s_per_direction"] for r in rows]
        ax.plot(x, y, "o-", label=f"{workers} workers")
        ax.plot(x, [y[-1] * xi / x[-1] for xi in x], "--", color="grey", label="linear")
        ax.set_xlabel("triangles (thousands)")
        ax.set_ylabel("ms per direction (wall)")
        ax.set_title(f"face sets + marks, bunny, {directions} directions")
        ax.legend()
        fig.tight_layout()
        fig.savefig(os.path.join(HERE, "out", "facesets-scaling.png"), dpi=100)
    except ImportError:
        pass
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--faces", type=int, default=400_000)
    ap.add_argument("--directions", type=int, default=600)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scaling", type=str, default="")
    a = ap.parse_args()
    t = time.perf_counter()
    V, F = bunny_mesh(a.faces)
    t_mesh = time.perf_counter() - t
    # warm the JIT cache outside the timed run
    small = bunny_mesh(2000)
    compute_face_sets(*small, FaceSetOptions(sampling=DirectionOptions(budget=4)))
    t = time.perf_counter()
    fs = compute_face_sets(V, F, FaceSetOptions(sampling=DirectionOptions(budget=a.directions), workers=a.workers))
    total = time.perf_counter() - t
    rss_run = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    out = {
        "faces": len(F),
        "vertices": len(V),
        "mesh_build_s": t_mesh,
        "directions": len(fs.sampled),
        "workers": a.workers,
        "face_sets": fs.n_labels,
        "incidence_nnz": len(fs.members),
        "marked_fraction": float(fs.marked.mean()),
        "total_s": total,
        "s_per_direction": total / len(fs.sampled),
        "timings_s": fs.timings_s,
        "peak_rss_gb": rss_run,
        "target": {"total_s": 30.0, "peak_rss_gb": 4.0},
    }
    out["meets_target"] = bool(total <= 30.0 and rss_run < 4.0)
    del fs
    dirs = np.random.default_rng(1).normal(size=(4, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    out["same_sets_pairwise_marks"] = compare_marking(V, F, dirs)
    brute = brute_pairs_time(V, F, dirs[0])
    out["bruteforce_all_pairs_one_direction_s_extrapolated"] = brute
    out["speedup_vs_bruteforce"] = brute / out["same_sets_pairwise_marks"]["winding_total_s_per_direction_median"]
    if a.scaling:
        out["scaling"] = scaling([int(x) for x in a.scaling.split(",")], 60, a.workers)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
