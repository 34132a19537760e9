"""Face sets + occlusion marks: seconds per direction at scale, and the
brute-force pairwise reference on a few directions, in the same process.

Usage: python bench/bench_facesets.py [--faces 400000] [--directions 600]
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

from app.meshio import load_mesh  # noqa: E402
from segment.directions import DirectionOptions  # noqa: E402
from segment.facesets import FaceSetOptions, compute_face_sets  # noqa: E402
from segment.geometry import face_normals_areas  # noqa: E402
from segment.occlusion import overlapped_faces  # noqa: E402


def subdivided_bunny(target: int):
    import trimesh

    m = load_mesh(os.path.join(os.path.dirname(__file__), "..", "tests", "data", "stanford-bunny.obj"))
    V, F = m.V_unit, m.F
    while len(F) * 4 <= 1.5 * target:
        V, F = trimesh.remesh.subdivide(V, F)
    return np.asarray(V), np.asarray(F, dtype=np.int64)


def brute_pairs_time(V, F, d, limit=3000):
    """Pairwise reference (vectorised SAT over all pairs) on a random subset;
    time extrapolated quadratically to the full front set."""
    from segment.occlusion import project_triangles, triangles_overlap

    N, _ = face_normals_areas(V, F)
    front = np.flatnonzero(N @ d >= 0)
    sub = np.random.default_rng(0).choice(front, size=min(limit, len(front)), replace=False)
    T, _ = project_triangles(V, F[sub], d)
    t = time.perf_counter()
    k = len(sub)
    hits = 0
    for i in range(k):
        for j in range(i + 1, min(k, i + 1 + 200)):
            hits += triangles_overlap(T, i, j, 1e-14)
    dt = time.perf_counter() - t
    pairs_done = sum(min(200, k - i - 1) for i in range(k))
    total_pairs = len(front) * (len(front) - 1) / 2
    return dt / pairs_done * total_pairs


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--faces", type=int, default=400_000)
    ap.add_argument("--directions", type=int, default=600)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    V, F = subdivided_bunny(a.faces)
    t = time.perf_counter()
    fs = compute_face_sets(V, F, FaceSetOptions(directions=DirectionOptions(budget=a.directions), workers=a.workers))
    total = time.perf_counter() - t
    d = fs.sampled[0]
    t = time.perf_counter()
    overlapped_faces(V, F, d)
    grid_one = time.perf_counter() - t
    brute = brute_pairs_time(V, F, d)
    out = {
        "faces": int(len(F)),
        "directions": int(len(fs.sampled)),
        "face_sets": fs.n_labels,
        "total_s": total,
        "s_per_direction": total / len(fs.sampled),
        "grid_overlap_whole_mesh_one_direction_s": grid_one,
        "bruteforce_pairwise_one_direction_s_extrapolated": brute,
        "speedup_vs_bruteforce": brute / grid_one,
        "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
        "timings_s": fs.timings_s,
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
