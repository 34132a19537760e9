"""The whole pipeline, shared by the CLI and the service.

``run_pipeline(mesh, params, out_dir, until=...)`` resolves the job's inputs
(failing fast on bad ones), runs the stages of :mod:`pipeline.stages` in
order on the unit-cube mesh (Sec. 8.1) and writes every artifact in input
units with :mod:`pipeline.export`, then ``report.json``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from mold.assembly import Assembly
from mold.certify import Verdict, check_build_volume, check_height_fields, check_shell
from mold.pieces import solid_checks
from pipeline import export, report
from pipeline.fabrication import Fabrication, fabrication
from pipeline.inputs import RELAX_DEPTH_SHARE, Inputs, resolve_inputs, size_warnings
from pipeline.memory import check_budget, estimate_after_facesets, estimate_before_facesets, release_freed
from pipeline.merges import merge_pieces
from pipeline.meshio import CleanMesh, write_json, write_ply
from pipeline.options import StageOptions, stage_options
from pipeline.params import JobParams
from pipeline.progress import within_rounds
from pipeline.repair import (
    find_offenders,
    frozen_outside,
    islands,
    take_out,
    take_out_mask,
    take_out_memberships,
    unreachable,
    valid_start,
    violating_segments,
)
from pipeline.stages import (
    ChannelStage,
    DeformationStage,
    FaceSetStage,
    FastenerStage,
    PrintStage,
    Progress,
    SegmentationStage,
    cavity_surface,
    no_progress,
    run_certify,
    run_channels,
    run_deformation,
    run_facesets,
    run_fasteners,
    run_pieces,
    run_print_parts,
    run_segmentation,
)
from segment.expansion.driver import restart_processes
from segment.facesets import FaceSets
from segment.parallel import fork_submit

#: Version of report.json's layout: raised when a key changes meaning or goes.
REPORT_SCHEMA_VERSION = 2

Stage = Literal["facesets", "segment", "deform", "mold"]
STAGES: tuple[Stage, ...] = ("facesets", "segment", "deform", "mold")


@dataclass
class PipelineResult:
    """What a run produced; a stage not run is None.

    Attributes
    ----------
    mesh : CleanMesh
    fabrication : Fabrication
    facesets : FaceSetStage
    segmentation : SegmentationStage or None
    deformation : DeformationStage or None
    pieces : Assembly or None
        Mold pieces or milled parts.
    print_parts : PrintStage or None
    channels : ChannelStage or None
        Pour orientation, sprue and vents (mold mode with channels).
    fasteners : FastenerStage or None
        Flanges and keys (mold mode with either).
    verdict : Verdict or None
        The checks of the outputs (None before deformation).
    report : dict
        What ``report.json`` holds.
    """

    mesh: CleanMesh
    fabrication: Fabrication
    facesets: FaceSetStage
    segmentation: SegmentationStage | None = None
    deformation: DeformationStage | None = None
    pieces: Assembly | None = None
    print_parts: PrintStage | None = None
    channels: ChannelStage | None = None
    fasteners: FastenerStage | None = None
    verdict: Verdict | None = None
    report: dict = field(default_factory=dict)


def run_pipeline(
    mesh: CleanMesh,
    params: JobParams,
    out_dir: str,
    until: Stage = "mold",
    progress: Progress = no_progress,
    previous_dir: str | None = None,
    workers: int = 2,
    memory_budget: int = 0,
) -> PipelineResult:
    """Run the pipeline up to stage ``until`` and write its artifacts.

    Parameters
    ----------
    mesh : CleanMesh
        Cleaned input (input units).
    params : JobParams
    out_dir : str
        Created if missing.
    until : {"facesets", "segment", "deform", "mold"}
    progress : callable
        ``progress(stage, fraction, message)``.
    previous_dir : str, optional
        Output directory of an earlier run on the same mesh: segmentation
        starts from its labeling (more expansion moves under the new
        constraints, as the paper's interface does).
    workers : int
        CPU workers of the parallel stages (face sets, restarts).
    memory_budget : int
        Bytes the job may use (0: no budget); checked against
        :mod:`pipeline.memory`'s estimates before the face sets and again
        before the segmentation problem is built.

    Returns
    -------
    PipelineResult

    Raises
    ------
    pipeline.memory.MemoryBudgetExceeded
        The estimate exceeds ``memory_budget`` (a ``ValueError``).
    ValueError
        Bad constraint regions, build volume or previous labeling (before
        any long work), and :class:`segment.constraints.InfeasibleConstraints`
        right after the face sets, before segmentation.
    """
    opts = stage_options(params, workers)
    fab = opts.fabrication
    factor = 1.0
    if params.target_size is not None:
        factor = params.target_size / max(float(np.ptp(mesh.V, axis=0).max()), 1e-300)
        mesh = mesh.scaled(factor)
    inputs = resolve_inputs(mesh, params, fab, previous_dir)
    processes = restart_processes(params.restarts, workers)
    rounds = runs_removal_rounds(len(mesh.F), params, until)
    repairs = repair_budget(len(mesh.F), params, until)
    second_labeling = rounds or repairs > 0  # a round holds a second labeling in memory
    check_budget(estimate_before_facesets(len(mesh.F), params.direction_budget, processes, until == "facesets",
                                          second_labeling), memory_budget)
    os.makedirs(out_dir, exist_ok=True)
    write_ply(os.path.join(out_dir, "mesh.ply"), mesh.V, mesh.F)

    fss = run_facesets(mesh, opts, inputs, params.seed, progress)
    fs = fss.facesets
    release_freed()
    need = estimate_after_facesets(len(mesh.F), len(fs.members), processes, second_labeling)
    timings = dict(fss.timings_s)
    result = PipelineResult(mesh=mesh, fabrication=fab, facesets=fss)
    rep: dict = {
        "schema_version": REPORT_SCHEMA_VERSION,
        "unit": params.unit,
        "warnings": size_warnings(mesh, params.unit),
        "scale": {"factor": factor, "longest_side": float(np.ptp(mesh.V, axis=0).max())},
        "params": params.model_dump(),
        "input": mesh.summary(),
        "facesets": report.facesets_summary(fs, len(mesh.F), fss.accessibility),
        "constraints": {
            "no_seam_faces": int(inputs.no_seam.sum()) if inputs.no_seam is not None else 0,
            "no_deform_faces": int(inputs.no_deform.sum()) if inputs.no_deform is not None else 0,
            "started_from_previous": previous_dir is not None,
        },
        "memory": {"estimate_bytes": need.bytes, "budget_bytes": memory_budget or None},
    }
    result.report = rep
    if until == "facesets":
        export.write_facesets(out_dir, fs, rep["facesets"])
        rep["timings_s"] = timings
        return result

    check_budget(need, memory_budget)
    segs = _segment(mesh, fs, opts, inputs, params, progress, None)
    timings.update(segs.timings_s)
    release_freed()
    asm = None
    memo: dict | None = {} if second_labeling else None  # segments deformed once, reused by later passes
    if fab.deform and until in ("deform", "mold"):
        segs, result.deformation = _segment_and_deform(result, fs, segs, params, opts, inputs, progress, timings,
                                                       repairs, memo)
        if until == "mold" and fab.pieces == "mold" and params.removal_rounds:
            if rounds:
                segs, result.deformation, asm = _removal_rounds(result, segs, params, opts, inputs, progress,
                                                                timings, repairs, memo)
                t = time.perf_counter()
                segs, result.deformation, asm, rep["piece_merges"] = merge_pieces(
                    mesh, fs, segs, result.deformation, asm, opts, inputs, params, progress, memo)
                timings["piece_merges"] = time.perf_counter() - t
            else:
                rep["removal_repair"] = {"rounds": 0, "skipped": f"{len(mesh.F):,} faces: removal rounds run up to "
                                         f"{ROUND_MAX_FACES:,} (a round holds a second labeling in memory)"}
                rep["piece_merges"] = {"skipped": f"{len(mesh.F):,} faces: piece merges run with the removal rounds"}
    result.segmentation = segs
    labels = report.segmentation_labels(mesh, segs)
    seg_files = fork_submit(export.write_segmentation, out_dir, mesh, segs, labels,  # beside the later stages
                            fork=workers > 1 and until != "segment")
    rep.update(report.segmentation_report(mesh, segs, labels))
    if until != "segment":
        finish = _later_stages(result, params, opts, inputs, out_dir, until, progress, timings, asm)
        t = time.perf_counter()
        progress("certify", 0.0, "checking the result")
        result.verdict = _with_build_volume(
            run_certify(mesh, segs.segmentation, result.deformation, result.pieces, result.print_parts, opts,
                        inputs.max_deviation, None if result.channels is None else result.channels.cut,
                        None if result.fasteners is None or result.fasteners.done is None
                        else result.fasteners.done.keys),
            result, params)
        if finish is not None:  # the pieces' files, written meanwhile
            finish()
        progress("certify", 1.0, "manufacturable" if result.verdict.manufacturable else "not manufacturable")
        timings["certify"] = time.perf_counter() - t
    export.write_viewer(out_dir, mesh, segs, result.deformation, params.unit, inputs.no_seam, inputs.no_deform)
    seg_files.result()
    rep["timings_s"] = timings
    result.report = {"verdict": report.verdict_json(result.verdict, until), **rep}
    write_json(os.path.join(out_dir, "report.json"), result.report)
    return result


def _past_build_volume(after: Assembly, before: Assembly, result: PipelineResult, params: JobParams) -> bool:
    """Whether a piece within the build volume before is over it after."""
    if params.build_volume is None or result.segmentation is None:
        return False
    seg = result.segmentation.segmentation
    fr = result.facesets.facesets.frames
    frames = None if fr is None else fr[seg.seg_label]
    diag = float(np.linalg.norm(np.ptp(result.mesh.V, axis=0)))
    over = [set(check_build_volume(export.stock_sizes(a, seg.segment_directions, result.fabrication, frames),
                                   params.build_volume, 1e-6 * diag)[1]["pieces_over"]) for a in (before, after)]
    return bool(over[1] - over[0])


def _with_build_volume(verdict: Verdict, result: PipelineResult, params: JobParams) -> Verdict:
    """The verdict plus the build volume, checked on the pieces as exported: the
    deformation moves segments after the face sets were trimmed to the box."""
    if params.build_volume is None or result.pieces is None or result.segmentation is None:
        return verdict
    seg = result.segmentation.segmentation
    fr = result.facesets.facesets.frames
    sizes = export.stock_sizes(result.pieces, seg.segment_directions, result.fabrication,
                               None if fr is None else fr[seg.seg_label])
    diag = float(np.linalg.norm(np.ptp(result.mesh.V, axis=0)))
    reasons, measured = check_build_volume(sizes, params.build_volume, 1e-6 * diag)
    return Verdict(verdict.manufacturable and not reasons, verdict.reasons + reasons,
                   {**verdict.measured, "build_volume": measured})


#: Removal rounds run on meshes up to this many faces: a round holds a second
#: labeling problem next to the first, which at 400k faces took the peak from
#: 2.6 GB to 6.7 GB and the run from 205 s to 490 s (CHANGELOG).
ROUND_MAX_FACES = 100_000


def runs_removal_rounds(n_faces: int, params: JobParams, until: Stage = "mold") -> bool:
    """Whether a run of ``n_faces`` faces up to stage ``until`` has removal rounds
    (mold mode with ``removal_rounds``, at most :data:`ROUND_MAX_FACES` faces)."""
    fab = fabrication(params.mode)
    return (until == "mold" and fab.deform and fab.pieces == "mold" and params.removal_rounds > 0
            and n_faces <= ROUND_MAX_FACES)


def repair_budget(n_faces: int, params: JobParams, until: Stage = "mold") -> int:
    """Repair rounds a run of ``n_faces`` faces up to stage ``until`` may have:
    ``params.repair_rounds`` when it deforms, at most :data:`ROUND_MAX_FACES`
    faces, else 0."""
    fab = fabrication(params.mode)
    ok = fab.deform and until in ("deform", "mold") and n_faces <= ROUND_MAX_FACES
    return params.repair_rounds if ok else 0


#: Face rings around the pieces still to fix that a local removal round may relabel.
LOCAL_ROUND_RINGS = 12


def _segment(mesh: CleanMesh, fs, opts: StageOptions, inputs: Inputs, params: JobParams, progress: Progress,
             labels0) -> SegmentationStage:
    return run_segmentation(mesh, fs, opts, inputs, seed=params.seed, seam_cost=params.seam_cost,
                            ao_rays=params.ao_rays, hidden_power=params.hidden_power, progress=progress,
                            labels0=labels0)


def _segment_and_deform(
    result: PipelineResult, fs: FaceSets, segs: SegmentationStage, params: JobParams, opts: StageOptions,
    inputs: Inputs, progress: Progress, timings: dict, repairs: int, memo: dict | None = None,
) -> tuple[SegmentationStage, DeformationStage]:
    """Deform; while faces end up beyond the deviation tolerance, take them and
    the islands of the segments failing C1/C2 out of their face sets and
    re-optimise from the current labeling (:mod:`pipeline.repair`), at most
    ``repairs`` times (:func:`repair_budget`). Segments that fail C1/C2 within
    the tolerance alone start no round: the removal rounds fix those
    locally, where a repair round re-labels the whole mesh. ``memo``: the
    segments deformed so far (:func:`deform.deformation.deform_segments`)."""
    mesh = result.mesh
    history: list[dict] = []
    p = _pass_progress(progress, 0, repairs)
    while True:
        dfm = run_deformation(mesh, segs.segmentation, opts, inputs, p, memo)
        timings["deform"] = timings.get("deform", 0.0) + dfm.timings_s["deform"]
        release_freed()
        if len(history) == repairs:  # no round left: nothing to locate
            break
        off = find_offenders(mesh, segs.segmentation, dfm, inputs.max_deviation)
        row = {"round": len(history), "pieces": segs.segmentation.n_segments, "far_faces": off.far_faces,
               "failing_segments": off.failing_segments, "max_distance": off.max_distance, "dropped": 0}
        history.append(row)
        if not off.far_faces:
            break
        fs, row["dropped"] = take_out(fs, islands(fs, mesh.F, segs.segmentation.labels, off.faces))
        if row["dropped"] == 0:
            break
        p = _pass_progress(progress, len(history), repairs)
        p("segment", 0.0, f"{row['dropped']} memberships taken out")
        segs = _segment(mesh, fs, opts, inputs, params, p, valid_start(fs, segs.segmentation.labels))
        timings["segment"] = timings.get("segment", 0.0) + segs.timings_s["segment"]
    result.report["repair"] = {"rounds": sum(1 for r in history if r["dropped"]), "history": history,
                               "tolerance": inputs.max_deviation}
    if repairs < params.repair_rounds:
        result.report["repair"]["skipped"] = (f"{len(mesh.F):,} faces: repair rounds run up to {ROUND_MAX_FACES:,} "
                                              "(a round holds a second labeling in memory)")
    if dfm.tilts is not None and dfm.tilts.tilted:  # the pieces are pulled along the tilted directions
        segs = replace(segs, segmentation=replace(segs.segmentation, segment_directions=dfm.tilts.directions))
    return segs, dfm


def _pass_progress(progress: Progress, k: int, repairs: int) -> Progress:
    """Deformation pass ``k`` of at most ``repairs + 1`` (and the labeling
    before it), reported within the ``deform`` stage so that the overall
    percent never goes back (the plain ``progress`` when no round may run)."""
    return progress if repairs == 0 else within_rounds(progress, "deform", k, repairs + 1, "pass")


def _removal_rounds(
    result: PipelineResult, segs: SegmentationStage, params: JobParams, opts: StageOptions, inputs: Inputs,
    progress: Progress, timings: dict, repairs: int, memo: dict | None = None,
) -> tuple[SegmentationStage, DeformationStage, Assembly]:
    """Build the pieces; while some are blocked by the cast or are no height
    field after deformation, take the faces of the blocked ones out of every
    label whose direction they cannot see out along, and the flipped islands
    of the folded ones out of the labels where they are flipped; when only
    shell violations are left, take the smaller segment at each violating
    seam out of its label (:func:`pipeline.repair.violating_segments`); re-optimise
    from the current labeling, deform and build again (at most
    ``params.removal_rounds`` times, and only while a round improves on the
    best so far), keeping the best result (fewest failures as
    :func:`_round_row` counts them, then fewest pieces). The first round
    re-optimises everywhere; later ones only within
    :data:`LOCAL_ROUND_RINGS` face rings of what is left to fix
    (:func:`pipeline.repair.frozen_outside`), so that they cannot trade the
    pieces fixed so far for new failures elsewhere."""
    mesh, fs = result.mesh, result.facesets.facesets
    dfm = result.deformation
    assert dfm is not None
    t = time.perf_counter()
    asm = run_pieces(mesh, segs.segmentation, dfm, opts, params.wall_thickness, params.contact_width, progress)
    timings["mold"] = time.perf_counter() - t
    best = (segs, dfm, asm, result.report.get("repair"))
    history = [_round_row(0, segs, dfm, asm)]
    kept = 0
    while len(history) <= params.removal_rounds:
        row = history[-1]
        stuck, folded = row["blocked_by_cast"], row["failing_segments"]
        if not stuck and not folded and not row["shell_pairs"]:
            break
        sg = segs.segmentation
        drop = unreachable(mesh.V_unit, mesh.F, fs, sg.segment_of_face, stuck,
                           RELAX_DEPTH_SHARE * inputs.max_deviation / mesh.scale)
        if folded:  # as a repair round does: their flipped islands need not be turned around
            drop |= take_out_mask(fs, islands(fs, mesh.F, sg.labels, np.isin(sg.segment_of_face, folded)))
        if not stuck and not folded:  # the most disruptive: only when nothing else is left to fix
            drop |= violating_segments(fs, sg.labels, sg.segment_of_face, sg.violations.seam_faces)
        fs, row["dropped"] = take_out_memberships(fs, drop)
        if row["dropped"] == 0:
            break
        fs_round = fs
        if len(history) > 1:  # after a global round, only near what is left to fix
            about = np.isin(sg.segment_of_face, stuck + folded)
            if not (stuck or folded):
                about[sg.violations.seam_faces.ravel()] = True
            if about.any():
                fs_round, row["frozen"] = take_out_memberships(
                    fs, frozen_outside(fs, segs.graph, sg.labels, about, LOCAL_ROUND_RINGS))
        rp = within_rounds(progress, "repair", len(history) - 1, params.removal_rounds)
        rp("segment", 0.0, f"{row['dropped']} memberships taken out")
        segs = _segment(mesh, fs_round, opts, inputs, params, rp, valid_start(fs_round, sg.labels))
        timings["segment"] = timings.get("segment", 0.0) + segs.timings_s["segment"]
        segs, dfm = _segment_and_deform(result, fs_round, segs, params, opts, inputs, rp, timings, repairs, memo)
        t = time.perf_counter()
        asm = run_pieces(mesh, segs.segmentation, dfm, opts, params.wall_thickness, params.contact_width, rp)
        timings["mold"] += time.perf_counter() - t
        history.append(_round_row(len(history), segs, dfm, asm))
        if _rank(history[-1]) >= _rank(history[kept]):  # no better: stop here, keep the best
            break
        best, kept = (segs, dfm, asm, result.report.get("repair")), len(history) - 1
    segs, dfm, asm, repair = best
    result.report["repair"] = repair
    result.report["removal_repair"] = {"rounds": sum(1 for r in history if r["dropped"]), "history": history,
                                       "kept": kept}
    return segs, dfm, asm


def _round_row(k: int, segs: SegmentationStage, dfm: DeformationStage, asm: Assembly) -> dict:
    """What a built result leaves to fix, checked on the outputs as the verdict
    checks them (``dropped`` is filled in by the round that starts from it).
    ``failures`` counts pieces that cannot leave, overlapping pairs, segments
    failing C1/C2 and pairs of segments whose seam violates the shell
    constraint somewhere."""
    V, F, sof = dfm.V, dfm.F, dfm.deformation.segment_of_face
    D = segs.segmentation.segment_directions
    folded = sorted({int(r.where["segment"]) for r in check_height_fields(V, F, sof, D)[0]})
    shell = check_shell(V, F, sof, D)[0]
    pairs = len(shell[0].where["segment_pairs"]) if shell else 0
    failures = sum(not r["removable"] for r in asm.removal) + len(asm.overlaps) + len(folded) + pairs
    return {"round": k, "pieces": segs.segmentation.n_segments, "failures": failures,
            "blocked_by_cast": [r["piece"] for r in asm.removal if r["blocked_by_cast"]],
            "failing_segments": folded, "shell_pairs": pairs, "dropped": 0}


def _rank(row: dict) -> tuple[int, int]:
    return row["failures"], row["pieces"]


def _later_stages(
    result: PipelineResult,
    params: JobParams,
    opts: StageOptions,
    inputs: Inputs,
    out_dir: str,
    until: Stage,
    progress: Progress,
    timings: dict,
    asm: Assembly | None = None,
) -> Callable[[], None] | None:
    """Deformation and pieces (or printed parts) with their artifacts and report sections
    (``asm``: the pieces, when already built). The pieces' files are written in a
    forked process while the caller certifies them; the returned callable
    waits for them and adds the report's ``mold`` section (None: no pieces)."""
    mesh, segs, rep, fab = result.mesh, result.segmentation, result.report, result.fabrication
    assert segs is not None
    seg = segs.segmentation
    if not fab.deform:
        pp = run_print_parts(mesh, seg, params.overhang_angle, params.seed, progress)
        files, frames = export.write_print_parts(out_dir, pp)
        rep["print"] = report.print_report(pp, segs, params.overhang_angle, params.unit, files, frames)
        write_json(os.path.join(out_dir, "print", "manifest.json"), rep["print"])
        timings["print"] = pp.timings_s["print"]
        result.print_parts = pp
        return None
    dfm = result.deformation
    assert dfm is not None
    export.write_deformation(out_dir, dfm, report.deformed_labels(segs, dfm))
    rep["deformation"] = report.deformation_report(dfm)
    if until == "deform":
        return None
    t = time.perf_counter()
    if asm is None:
        asm = run_pieces(mesh, seg, dfm, opts, params.wall_thickness, params.contact_width, progress)
    timings["mold"] = timings.get("mold", 0.0) + time.perf_counter() - t
    if opts.channels is not None:
        ch = run_channels(dfm, asm, params.unit, opts.channels, progress, opts.cavity_scale)
        timings.update(ch.timings_s)
        result.channels = ch
        rep["channels"] = report.channels_report(ch, params.unit)
        if ch.skipped:
            rep["warnings"].append(ch.skipped)
        if ch.cut is not None:
            asm = replace(asm, solids=ch.cut.solids, checks=[solid_checks(p) for p in ch.cut.solids])
    if opts.fasteners is not None:
        cut = None if result.channels is None else result.channels.cut
        fs = run_fasteners(dfm, seg, asm, params.unit, opts.fasteners, cut, progress, opts.cavity_scale)
        timings.update(fs.timings_s)
        result.fasteners = fs
        rep["fasteners"] = report.fasteners_report(fs, params.unit)
        if fs.skipped:
            rep["warnings"].append(fs.skipped)
        if fs.done is not None and _past_build_volume(replace(asm, solids=fs.done.solids), asm, result, params):
            why = ("flanges and keys were taken back: they made pieces larger than the build volume")
            fs = replace(fs, done=None, skipped=why)
            result.fasteners = fs
            rep["fasteners"] = report.fasteners_report(fs, params.unit)
            rep["warnings"].append(why)
        if fs.done is not None:
            asm = replace(asm, solids=fs.done.solids, checks=[solid_checks(p) for p in fs.done.solids])
            if result.channels is not None and cut is not None:  # the channels are checked on the final pieces
                result.channels.cut = replace(cut, solids=fs.done.solids)
            loose = [r["pieces"] for r in fs.done.walls if r["bolts"] == 0]
            if loose and opts.fasteners.flanges:
                rep["warnings"].append(f"{len(loose)} of {len(fs.done.walls)} pairs of neighbouring pieces have no "
                                       "flange bolt (no room beside the pieces): hold those with clamps or straps; "
                                       "report.json fasteners.pairs lists them")
    progress("export", 0.0, "writing the pieces")
    fr = result.facesets.facesets.frames
    feats = report.piece_features(result.channels, len(asm.solids), result.fasteners)
    pour = result.channels.pour.up if result.channels is not None and result.channels.pour is not None else None
    cavity = replace(dfm, V=cavity_surface(dfm.V, opts.cavity_scale))  # the cast as the mold holds it
    build_frames = None if fr is None else fr[seg.seg_label]
    result.pieces = asm

    def write() -> tuple[list[dict], float]:
        t = time.perf_counter()
        files = export.write_pieces(out_dir, asm, cavity, seg.segment_directions, fab, params.unit, build_frames,
                                    features=feats, pour_up=pour)
        return files, time.perf_counter() - t

    writing = fork_submit(write, fork=opts.expansion.workers > 1)  # beside the certification

    def finish() -> None:
        artifacts, timings["export"] = writing.result()
        rep["mold"] = report.mold_report(asm, params.unit, artifacts, feats)
        rep["mold"]["cavity_scale"] = opts.cavity_scale

    return finish
