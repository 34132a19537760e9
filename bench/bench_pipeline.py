"""Pipeline benchmark: time and peak resident memory of each stage of ``run``.

Runs the whole pipeline (defaults, 600 directions) on the shared bunny
Loop-subdivided and decimated to 50k, 100k, 200k and 400k faces (one body,
as ``bench_facesets.py`` makes them) and on a mesh of 50 separate spheres
(icospheres of 5,120 faces: 256,000 faces). Each case runs in a fresh
process; a sampler thread reads the memory of that process and of every
process it started (the restart workers) from /proc every ``--interval`` s
(default 1; reading smaps_rollup of a multi-GB process often slows the run) and charges
it to the stage running then, so numpy's and numba's allocations count
(tracemalloc would miss them). The peak is the sum of the processes' PSS:
the forked workers share the parent's pages, which a sum of RSS would count
once per worker (reported too, as ``peak_rss_sum_mb``). Prints JSON and
writes ``pipeline.png`` (time and peak memory against faces) into ``--out``.

Usage: python bench/bench_pipeline.py [--sizes 50000,100000] [--bodies 50] [--body-level 4] [--directions 600]
       [--repeat 3] [--interval 1.0] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))


def tree_memory(pid: int) -> tuple[int, int]:
    """Resident bytes of ``pid``'s process tree: (sum of RSS, sum of PSS).

    RSS counts a page shared by forked restart workers once per process; PSS
    splits it among them, so its sum is the physical memory the tree holds."""
    from app.memory import tree_pids

    rss = pss = 0
    for p in tree_pids(pid):
        try:
            with open(f"/proc/{p}/smaps_rollup") as fh:
                for line in fh:
                    if line.startswith("Rss:"):
                        rss += int(line.split()[1]) * 1024
                    elif line.startswith("Pss:"):
                        pss += int(line.split()[1]) * 1024
        except (OSError, ValueError):
            continue
    return rss, pss


def case(kind: str, size: int, directions: int, level: int = 4, interval: float = 1.0) -> dict:
    """One run in this process: per-stage seconds and peak tree RSS."""
    import numpy as np
    import trimesh

    from pipeline.meshio import clean_mesh
    from pipeline.params import JobParams
    from pipeline.run import run_pipeline

    if kind == "bodies":
        parts = [trimesh.creation.icosphere(level, radius=8.0).apply_translation([30.0 * (i % 10), 30.0 * (i // 10), 0])
                 for i in range(size)]
        m = trimesh.util.concatenate(parts)
        V, F = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)
    else:
        from bench_facesets import bunny_mesh

        V, F = bunny_mesh(size)
        V = V * 100.0  # a 100 mm bunny
    mesh = clean_mesh(V, F)
    stage = {"name": "setup"}
    peaks: dict[str, int] = {}
    rss_peaks: dict[str, int] = {}
    seconds: dict[str, float] = {}
    started = {"t": time.perf_counter()}
    done = threading.Event()

    def sample():
        while not done.is_set():
            s = stage["name"]
            rss, pss = tree_memory(os.getpid())
            peaks[s] = max(peaks.get(s, 0), pss)
            rss_peaks[s] = max(rss_peaks.get(s, 0), rss)
            done.wait(interval)

    def progress(name: str, fraction: float, message: str) -> None:
        if name != stage["name"]:
            now = time.perf_counter()
            seconds[stage["name"]] = seconds.get(stage["name"], 0.0) + now - started["t"]
            stage["name"], started["t"] = name, now

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    t0 = time.perf_counter()
    res = run_pipeline(mesh, JobParams(direction_budget=directions), f"/tmp/bench-pipeline-{os.getpid()}",
                       progress=progress)
    total = time.perf_counter() - t0
    progress("end", 1.0, "")
    done.set()
    th.join()
    peaks.pop("setup", None)
    rss_peaks.pop("setup", None)
    seconds.pop("setup", None)
    failed: dict[str, int] = {}
    for r in res.report["verdict"]["reasons"]:
        failed[r["check"]] = failed.get(r["check"], 0) + 1
    return {"case": kind, "size": size, "faces": int(len(mesh.F)), "bodies": int(mesh.bodies),
            "directions": directions, "seconds": total, "stage_seconds": seconds,
            "stage_peak_pss_mb": {k: v / 2**20 for k, v in peaks.items()},
            "peak_pss_mb": max(peaks.values()) / 2**20 if peaks else None,
            "peak_rss_sum_mb": max(rss_peaks.values()) / 2**20 if rss_peaks else None,
            "estimate_mb": res.report["memory"]["estimate_bytes"] / 2**20,
            "pieces": res.report.get("pieces"), "manufacturable": res.report["verdict"]["manufacturable"],
            "failed_checks": failed}


def plot(rows: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    one = sorted((r for r in rows if r["case"] == "bunny"), key=lambda r: r["faces"])
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    for r in rows:
        mark = "o" if r["case"] == "bunny" else "s"
        a.plot(r["faces"], r["seconds"], mark, color="C0" if r["case"] == "bunny" else "C3")
        b.plot(r["faces"], r["peak_pss_mb"] / 1024, mark, color="C0" if r["case"] == "bunny" else "C3")
    if one:
        a.plot([r["faces"] for r in one], [r["seconds"] for r in one], "-", color="C0", label="bunny, one body")
        b.plot([r["faces"] for r in one], [r["peak_pss_mb"] / 1024 for r in one], "-", color="C0")
    a.axhline(90, ls=":", color="k", label="90 s target (400k)")
    b.axhline(4, ls=":", color="k", label="4 GB target")
    for r in one:
        if r["stage_seconds"].get("repair"):
            a.annotate("with removal rounds", (r["faces"], r["seconds"]), textcoords="offset points",
                       xytext=(6, -12), fontsize=8)
    thousands = matplotlib.ticker.FuncFormatter(lambda x, _: f"{x / 1000:.0f}k")
    for ax in (a, b):
        ax.xaxis.set_major_formatter(thousands)
    a.set(xlabel="faces", ylabel="run, s", title="time")
    b.set(xlabel="faces", ylabel="peak PSS of the process tree, GB", title="memory (squares: many bodies)")
    a.legend()
    b.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="50000,100000,200000,400000")
    ap.add_argument("--bodies", type=int, default=50, help="spheres of the many-body case (0: none)")
    ap.add_argument("--body-level", type=int, default=4, help="icosphere subdivisions of each body (4: 5,120 faces)")
    ap.add_argument("--directions", type=int, default=600)
    ap.add_argument("--out", default=os.path.join(HERE, "out", "pipeline"))
    ap.add_argument("--interval", type=float, default=1.0, help="memory sampling period, s")
    ap.add_argument("--repeat", type=int, default=1, help="runs per case (the row is the median run)")
    ap.add_argument("--case", nargs=2, metavar=("KIND", "SIZE"), help=argparse.SUPPRESS)  # the child's job
    a = ap.parse_args()
    if a.case:
        print(json.dumps(case(a.case[0], int(a.case[1]), a.directions, a.body_level, a.interval)))
        return
    os.makedirs(a.out, exist_ok=True)
    cases = [("bunny", int(s)) for s in a.sizes.split(",") if s] + ([("bodies", a.bodies)] if a.bodies else [])
    rows = []
    for kind, size in cases:
        runs = []
        for _ in range(a.repeat):
            out = subprocess.run([sys.executable, __file__, "--case", kind, str(size), "--directions",
                                  str(a.directions), "--body-level", str(a.body_level), "--interval", str(a.interval)],
                                 capture_output=True, text=True, env={**os.environ, "PYTHONPATH": HERE})
            if out.returncode != 0:
                runs = [{"case": kind, "size": size, "error": out.stderr.strip().splitlines()[-1:]}]
                break
            runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(json.dumps(runs[-1]), file=sys.stderr)
        runs.sort(key=lambda r: r.get("seconds", 0.0))
        row = runs[len(runs) // 2]
        if len(runs) > 1:
            row["all_seconds"] = [r["seconds"] for r in runs]
        rows.append(row)
    ok = [r for r in rows if "error" not in r]
    if ok:
        plot(ok, os.path.join(a.out, "pipeline.png"))
    print(json.dumps({"bench": "pipeline", "directions": a.directions, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
