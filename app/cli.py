"""``heightcut`` command line: facesets, segment, run; serve, worker, keys, openapi.

Bad input exits with code 2 and one readable line on stderr; success is 0.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from importlib import resources
from typing import get_args

from pydantic import ValidationError

from pipeline.params import JobParams, stored_params

DEMO_MESH = "spot.obj"


def _default_mesh() -> str:
    return str(resources.files("app") / "data" / DEMO_MESH)


def _choices(name: str) -> list[str]:
    """The values a Literal job parameter takes (the model decides them)."""
    return list(get_args(JobParams.model_fields[name].annotation))


def _add_common(p: argparse.ArgumentParser, cmd: str) -> None:
    """The flags of facesets, segment or run: each command takes those of the stages it runs."""
    level = {"facesets": 0, "segment": 1, "run": 2}[cmd]
    p.add_argument("mesh", nargs="?", default=None,
                   help="input mesh (STL, OBJ, PLY, OFF, GLB/glTF, 3MF); default: the embedded spot.obj")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--direction-budget", "--directions", type=int, dest="direction_budget",
                   help="directions sampled on the Gauss sphere (default 600)")
    p.add_argument("--gamma", type=float, help="relaxation threshold, unit-cube area (default 0.05)")
    p.add_argument("--seed", type=int, help="random seed (default 0)")
    p.add_argument("--mode", choices=_choices("mode"),
                   help="mold (shell constraint), mill or print (default mold)")
    p.add_argument("--overhang-angle", type=float, dest="overhang_angle", help="print mode: degrees (default 45)")
    p.add_argument("--build-volume", type=float, nargs=3, metavar=("DX", "DY", "DZ"), dest="build_volume",
                   help="largest piece, input units (DZ along the piece's direction)")
    p.add_argument("--max-deviation", type=float, dest="max_deviation",
                   help="largest distance between input and cast, input units (default 1%% of the diagonal)")
    p.add_argument("--unit", choices=_choices("unit"), help="unit of the input coordinates (default mm)")
    p.add_argument("--size", type=float, dest="target_size",
                   help="scale the input so its longest side is this long, in --unit (default: as it is)")
    p.add_argument("--params", help="JSON file with job parameters, incl. no_seam / no_deform regions "
                   "(flags override it)")
    p.add_argument("--workers", type=int, default=2, help="CPU worker processes of this run (default 2)")
    p.add_argument("--max-triangles", type=int, default=2_000_000, dest="max_triangles",
                   help="refuse larger meshes (default 2,000,000)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.add_argument("--memory-budget", dest="memory_budget", metavar="SIZE",
                   help="memory of this run and its workers, e.g. 4G: a run estimated to need more is refused "
                   "before its long stages, and a run that holds more is stopped (default: refuse what is "
                   "estimated to need more than 80%% of this machine's memory)")
    if level >= 1:  # segmentation
        p.add_argument("--label-cost", type=float, dest="label_cost",
                       help="lambda per label, unit cube (default 1000)")
        p.add_argument("--restarts", type=int, help="alpha-expansion restarts (default 4)")
        p.add_argument("--no-seam", dest="no_seam", metavar="JSON",
                       help="JSON file: a region {name, faces, strokes: [{points, radius, metric}]} or a list")
        p.add_argument("--no-deform", dest="no_deform", metavar="JSON",
                       help="JSON file: no-deformation region(s), as --no-seam")
        p.add_argument("--seam-cost", choices=_choices("seam_cost"), dest="seam_cost",
                       help="seam cost: length, or hidden in folds by ambient occlusion (default length)")
        p.add_argument("--hidden-power", type=float, dest="hidden_power",
                       help="exponent of the accessibility weight (default 2)")
        p.add_argument("--from", dest="from_dir",
                       help="start segmentation from the labeling in this earlier output directory")
    if level >= 2:  # deformation and pieces
        p.add_argument("--wall-thickness", type=float, dest="wall_thickness",
                       help="mold wall beyond the cast, input units")
        p.add_argument("--contact-width", type=float, dest="contact_width",
                       help="width of the contact walls between mold pieces, input units (default a fifth of the wall)")
        p.add_argument("--piece-back", choices=_choices("piece_back"), dest="piece_back",
                       help="mold pieces swept to a flat back (plane), by the wall only (shell), or flat with a "
                       "shell where a flat back reaches into the cast or another piece (mixed, default)")
        p.add_argument("--accessibility", choices=_choices("accessibility"),
                       help="experimental: exclude faces whose ray along a direction hits the surface from that "
                       "direction's face sets (default off)")
        p.add_argument("--strict", action="store_true", help="exit 3 when the result is not manufacturable")


class _InputFileError(ValueError):
    """A JSON file named on the command line cannot be read."""


def _read_json(flag: str, path: str):
    try:
        with open(path) as fh:
            return json.load(fh)
    except (OSError, json.JSONDecodeError) as exc:
        raise _InputFileError(f"cannot read {flag} {path}: {exc}") from None


def _params(ns: argparse.Namespace) -> JobParams:
    base: dict = _read_json("--params", ns.params) if ns.params else {}
    if isinstance(base, dict):  # files written before these became flags of the run, not job parameters
        base = stored_params(base)
    for k in (
        "direction_budget",
        "gamma",
        "seed",
        "label_cost",
        "restarts",
        "mode",
        "wall_thickness",
        "max_deviation",
        "contact_width",
        "unit",
        "target_size",
        "overhang_angle",
        "build_volume",
        "seam_cost",
        "hidden_power",
        "piece_back",
        "accessibility",
    ):
        v = getattr(ns, k, None)
        if v is not None:
            base[k] = v
    for k in ("no_seam", "no_deform"):
        path = getattr(ns, k, None)
        if path:
            regions = _read_json(f"--{k.replace('_', '-')}", path)
            base[k] = regions if isinstance(regions, list) else [regions]
    return JobParams(**base)


def _add_service(sub) -> None:
    def data_dir(p):
        p.add_argument(
            "--data-dir", dest="data_dir", help="data directory (env HEIGHTCUT_DATA_DIR, default ./heightcut-data)"
        )

    p = sub.add_parser("serve", help="HTTP API with its job workers")
    data_dir(p)
    p.add_argument("--host", help="bind address (default 127.0.0.1)")
    p.add_argument("--port", type=int, help="port (default 8000)")
    p.add_argument("--jobs", "--workers", dest="workers", type=int, metavar="N",
                   help="jobs run at once by the embedded worker (default 1; the CPU workers of one job are "
                   "HEIGHTCUT_JOB_WORKERS)")
    p.add_argument("--no-workers", action="store_true", help="API only; jobs run in `heightcut worker` processes")
    p.add_argument("--no-auth", action="store_true", help="no API keys (loopback addresses only)")
    p.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"])

    p = sub.add_parser("worker", help="job worker process (for API nodes started with --no-workers)")
    data_dir(p)
    p.add_argument("--jobs", "--threads", dest="threads", type=int, default=None, metavar="N",
                   help="jobs run at once (default: HEIGHTCUT_WORKERS or 1)")

    p = sub.add_parser("keys", help="create, revoke and list API keys")
    ks = p.add_subparsers(dest="keys_cmd", required=True)
    c = ks.add_parser("create", help="create a key; the key alone is printed on the last line")
    data_dir(c)
    c.add_argument("--name", default="default", help="a label for the key")
    r = ks.add_parser("revoke", help="revoke a key by id")
    data_dir(r)
    r.add_argument("key_id")
    lst = ks.add_parser("list", help="list keys (ids and names; keys themselves are not stored)")
    data_dir(lst)

    p = sub.add_parser("webhook-secret", help="print the secret that signs callbacks (created if missing)")
    data_dir(p)

    p = sub.add_parser("openapi", help="print the OpenAPI document (YAML)")
    p.add_argument("--out", help="write to this file instead of stdout")


class _Parser(argparse.ArgumentParser):
    """argparse with the promised one-line errors (exit 2), not a usage block."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("heightcut")
    except PackageNotFoundError:
        return "unknown"


#: Bad input, bad parameters, or a run over its memory budget.
EXIT_USAGE = 2


def _fail(msg: str) -> int:
    sys.stderr.write(f"heightcut: error: {msg}\n")
    return EXIT_USAGE


def main(argv: list[str] | None = None) -> int:
    ap = _Parser(prog="heightcut", description="Height-field decomposition for molds and 3-axis milling.")
    ap.add_argument("--version", action="version", version=f"heightcut {_version()}")
    sub = ap.add_subparsers(dest="cmd", required=True, parser_class=_Parser)
    for name, help_ in (
        ("facesets", "sample directions, build face sets and occlusion marks"),
        ("segment", "face sets + alpha-expansion segmentation"),
        ("run", "the whole pipeline: segment, deform, mold pieces"),
    ):
        _add_common(sub.add_parser(name, help=help_), name)
    _add_service(sub)
    ns = ap.parse_args(argv)
    if ns.cmd in ("serve", "worker", "keys", "openapi", "webhook-secret"):
        from app import service_cli

        return service_cli.dispatch(ns)

    from app.progress import ConsoleProgress
    from pipeline.meshio import MeshError, load_mesh
    from pipeline.run import Stage, run_pipeline

    try:
        params = _params(ns)
        if ns.workers < 1 or ns.max_triangles < 4:
            return _fail("--workers must be >= 1 and --max-triangles >= 4")
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(x) for x in err["loc"])
        msg = err["msg"].removeprefix("Value error, ")
        return _fail(f"invalid parameter {loc}: {msg}" if loc else f"invalid parameters: {msg}")
    except _InputFileError as exc:
        return _fail(str(exc))
    from app.settings import parse_size

    try:
        budget = parse_size(ns.memory_budget, "--memory-budget") if ns.memory_budget else 0
    except ValueError as exc:
        return _fail(str(exc))
    path = ns.mesh or _default_mesh()
    if not os.path.exists(path):
        return _fail(f"no such file: {path}")
    watch = _watch(budget)
    try:
        mesh = load_mesh(path, max_triangles=ns.max_triangles)
    except MeshError as exc:
        return _fail(f"{path}: {exc}")
    except MemoryError:
        return _fail(f"{path}: loading needs more memory than this machine has")
    until: Stage = {"facesets": "facesets", "segment": "segment", "run": "mold"}[ns.cmd]  # type: ignore[assignment]
    if os.path.exists(ns.out) and not os.path.isdir(ns.out):
        return _fail(f"--out {ns.out} is a file, not a directory")
    prog = ConsoleProgress(quiet=ns.quiet)
    try:
        res = run_pipeline(mesh, params, ns.out, until=until, progress=prog, previous_dir=getattr(ns, "from_dir", None),
                           workers=ns.workers, memory_budget=budget or _machine_budget())
    except ValueError as exc:
        prog.close()
        return _fail(str(exc).splitlines()[0])
    except OSError as exc:  # unwritable or full output directory
        prog.close()
        return _fail(f"cannot write to --out {ns.out}: {exc.strerror or exc}")
    except MemoryError:
        prog.close()
        return _fail("the run needs more memory than this machine has: lower --directions or --restarts, or "
                     "decimate the mesh")
    finally:
        watch.stop()
    prog.close()
    r = res.report
    for w in r.get("warnings", []):
        print(f"heightcut: warning: {w}", file=sys.stderr)
    if until == "facesets":
        print(
            f"{r['facesets']['face_sets']} face sets from {r['facesets']['directions_sampled']} directions -> {ns.out}"
        )
    else:
        print(f"{_verdict_line(r)}; {_summary(r)} -> {ns.out}")
        if getattr(ns, "strict", False) and r["verdict"]["manufacturable"] is False:
            return EXIT_NOT_MANUFACTURABLE
    return 0


def _watch(budget: int):
    """With ``--memory-budget``: stop the run (one line, exit 2) once it and its
    workers hold more (:class:`app.memory.MemoryWatch`)."""
    from app.memory import MemoryWatch, describe, kill_tree

    def over(pss: int) -> None:
        print(f"heightcut: error: the run held {describe(pss)}, more than --memory-budget {describe(budget)}, and "
              "was stopped: lower --directions or --restarts, or raise the budget", file=sys.stderr, flush=True)
        kill_tree(os.getpid(), include_root=False)
        os._exit(EXIT_USAGE)

    return MemoryWatch(os.getpid(), budget, over).start()


def _machine_budget() -> int:
    """Without ``--memory-budget``: refuse what would not fit in 80% of this machine's memory."""
    from app.settings import machine_memory

    return int(0.8 * machine_memory())


#: ``run --strict``: the result is not manufacturable.
EXIT_NOT_MANUFACTURABLE = 3


def _verdict_line(r: dict) -> str:
    """The verdict first: MANUFACTURABLE, or NOT MANUFACTURABLE with the failed checks."""
    v = r["verdict"]
    if v["manufacturable"] is None:
        return "NOT CHECKED (no mold: the run stopped before deformation)"
    if v["manufacturable"]:
        return "MANUFACTURABLE"
    counts: dict[str, int] = {}
    for reason in v["reasons"]:
        counts[reason["check"]] = counts.get(reason["check"], 0) + 1
    return "NOT MANUFACTURABLE (" + ", ".join(f"{k} x{n}" if n > 1 else k for k, n in counts.items()) + \
        "; see report.json verdict)"


def _summary(r: dict) -> str:
    what = "pieces" if "mold" in r else "segments"
    molds = r.get("mold", {}).get("molds", 1)
    line = (f"{r['pieces']} {what}{f' in {molds} molds' if molds > 1 else ''}, seam length {r['seam_length']:.4g}, "
            f"hard violations {r['energy']['hard_violations']}")
    dev = r["verdict"].get("measured", {}).get("deviation")
    if dev is not None:
        line += f", max deviation {dev['max_deviation_fraction']:.3%} of diagonal"
    if "mold" in r:
        line += f", {r['mold']['valid_pieces']}/{r['pieces']} closed pieces"
    return line


if __name__ == "__main__":
    raise SystemExit(main())
