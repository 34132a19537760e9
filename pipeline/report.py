"""The sections of ``report.json`` and of the label files, from the stage results.

Lengths and areas are in input units unless a name says otherwise; energies
are in unit-cube scale (Sec. 8.1), as the optimizer sees them.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from mold.assembly import Assembly
from mold.certify import Verdict
from mold.pieces import CAVITY_TOLERANCE, seals
from pipeline.meshio import CleanMesh
from pipeline.stages import ChannelStage, DeformationStage, FastenerStage, PrintStage, SegmentationStage
from segment.facesets import FaceSets
from segment.geometry import face_normals_areas
from segment.visibility import Accessibility

#: Violations listed by location in the report at most (all are counted).
MAX_LISTED = 1000


def verdict_json(verdict: Verdict | None, until: str) -> dict:
    """``report.json["verdict"]``: manufacturable or not, with every reason first.

    A run that stopped before the deformation has no mold to judge:
    ``manufacturable`` is None and the one reason says so.
    """
    if verdict is None:
        return {"manufacturable": None, "reasons": [
            {"check": "incomplete", "detail": f"the run stopped after '{until}': there is no mold to check",
             "where": {}}]}
    return verdict.to_dict()


def facesets_summary(fs: FaceSets, n_faces: int, acc: Accessibility | None = None) -> dict:
    """Sizes and counts of the face sets (``report.json["facesets"]``); with
    ``acc``, the memberships taken out for global accessibility."""
    sizes = np.diff(fs.members_indptr)
    access = None if acc is None else {
        "blocked_memberships": int(acc.blocked.sum()),
        "dropped_memberships": int(acc.dropped.sum()),
        "faces_blocked_everywhere": acc.kept_faces,
    }
    return {
        "accessibility": access,
        "directions_sampled": int(len(fs.sampled)),
        "face_sets": fs.n_labels,
        "faces": n_faces,
        "faces_per_set": {"min": int(sizes.min()), "median": float(np.median(sizes)), "max": int(sizes.max())},
        "marked_faces": int(fs.marked.sum()),
        "flipped_faces": int(fs.flipped.sum()),
        "timings_s": fs.timings_s,
    }


def labels_json(segment_of_face: np.ndarray, segment_directions: np.ndarray, areas: np.ndarray,
                flipped: np.ndarray, occluded: np.ndarray) -> dict:
    """``labels.json``: the segment of every face and each segment's numbers.

    Parameters
    ----------
    segment_of_face : (m,) int64
    segment_directions : (S, 3) float64
    areas, flipped, occluded : (S,) numbers
        Per segment: area, flipped and occluded face counts.
    """
    S = len(segment_directions)
    return {
        "segment_of_face": segment_of_face.astype(int).tolist(),
        "segments": [
            {
                "id": s,
                "direction": [float(x) for x in segment_directions[s]],
                "faces": int((segment_of_face == s).sum()),
                "area": float(areas[s]),
                "flipped_faces": int(flipped[s]),
                "occluded_faces": int(occluded[s]),
            }
            for s in range(S)
        ],
    }


def segmentation_labels(mesh: CleanMesh, stage: SegmentationStage) -> dict:
    """``labels.json`` of the segmentation on the input mesh."""
    seg = stage.segmentation
    _, A = face_normals_areas(mesh.V, mesh.F)
    seg_area = np.bincount(seg.segment_of_face, weights=A, minlength=seg.n_segments)
    # print mode marks nothing (no occlusion) while its overhanging faces count as flipped: occluded is 0 there
    return labels_json(seg.segment_of_face, seg.segment_directions, seg_area, seg.seg_flipped,
                       np.maximum(seg.seg_marked - seg.seg_flipped, 0))


def segmentation_report(mesh: CleanMesh, stage: SegmentationStage, labels: dict) -> dict:
    """Energy, violations with locations, seams, restarts and segments."""
    seg, g, F = stage.segmentation, stage.graph, mesh.F
    _, A = face_normals_areas(mesh.V, F)
    seam = seg.segment_of_face[g.dual_i] != seg.segment_of_face[g.dual_j]
    E = g.edges[g.dual_edge[seam]]
    seam_lengths = np.linalg.norm(mesh.V[E[:, 1]] - mesh.V[E[:, 0]], axis=1)
    seam_len = float(seam_lengths.sum())
    v, en = seg.violations, seg.energy
    out: dict = {
        "energy": {
            "total": en.total if en.hard_violations == 0 else None,
            "finite_part": en.seam + en.label_cost,
            "seam": en.seam,
            "label_cost": en.label_cost,
            "hard_violations": en.hard_violations,
        },
        "violations": {
            "count": v.count,
            "seam_edges": [
                {"faces": [int(a), int(b)], "segments": [int(seg.segment_of_face[a]), int(seg.segment_of_face[b])],
                 "midpoint": ((mesh.V[F[a]].mean(0) + mesh.V[F[b]].mean(0)) / 2).tolist()}
                for a, b in v.seam_faces[:MAX_LISTED]
            ],
            "unary_faces": v.unary_faces[:MAX_LISTED].tolist(),
        },
        "seam_length": seam_len,
    }
    acc = stage.accessibility
    if acc is not None:
        ea = 0.5 * (acc[g.dual_i[seam]] + acc[g.dual_j[seam]])
        out["seam_accessibility"] = {
            "mean_along_seams": float((ea * seam_lengths).sum() / max(seam_len, 1e-300)),
            "mean_surface": float((acc * A).sum() / A.sum()),
        }
    out["pieces"] = seg.n_segments
    out["expansion"] = {
        "restarts": [
            {"restart": r.restart, "hard_violations": r.energy.hard_violations,
             "energy": r.energy.seam + r.energy.label_cost, "sweeps": r.sweeps, "accepted_moves": r.accepted,
             "refined": r.refined}
            for r in seg.expansion.runs
        ],
        # None: a mesh of several bodies keeps each body's best restart (segment.bodies)
        "best_restart": seg.expansion.best.restart if seg.expansion.best.restart >= 0 else None,
        "phases_s": seg.expansion.timings_s,
        "merged_fragments": seg.merged_fragments,
    }
    out["segments"] = labels["segments"]
    return out


def deformed_labels(seg_stage: SegmentationStage, dfm: DeformationStage) -> dict:
    """``deformed_labels.json``: labels.json of the deformed (remeshed) surface."""
    seg, d = seg_stage.segmentation, dfm.deformation
    N, A = face_normals_areas(dfm.V, dfm.F)
    S, D = seg.n_segments, seg.segment_directions
    flipped = np.bincount(d.segment_of_face, weights=(np.einsum("ij,ij->i", N, D[d.segment_of_face]) < 0), minlength=S)
    return labels_json(d.segment_of_face, D, np.bincount(d.segment_of_face, weights=A, minlength=S), flipped,
                       np.array([s.overlapping_after for s in d.segments]))


def deformation_report(dfm: DeformationStage) -> dict:
    """Per-segment deformation numbers, the deviation and the failing segments."""
    d = dfm.deformation
    return {
        "segments": [asdict(s) for s in d.segments],
        "hausdorff_fraction": dfm.deviation.fraction,
        "failing_segments": d.failing_segments,
        "all_height_fields": not d.failing_segments,
        "tilted_directions": [] if dfm.tilts is None else dfm.tilts.tilted,
    }


def mold_report(asm: Assembly, unit: str, artifacts: list[dict], features: list[list[dict]] | None = None) -> dict:
    """``report.json["mold"]``: every piece's checks, overlaps, removal and cavity
    (and ``features``, the channels cut into each piece)."""
    S = len(asm.solids)
    walls, rem, mold = asm.walls, asm.removal, asm.options.kind == "mold"
    per = []
    for s in range(S):
        per.append({
            "piece": s,
            "mold": int(asm.groups.segment[s]) if asm.groups is not None else 0,
            "watertight": asm.checks[s]["watertight"],
            "volume": asm.checks[s]["volume"],
            "manifold_status": asm.manifold_status[s],
            "cast_overlap_volume": asm.cast_overlap[s] if asm.cast_overlap else None,
            "blocking_contact_edges": int(walls.blocking_edges[s]) if walls is not None else None,
            "line_contact_edges": int(walls.line_edges[s]) if walls is not None else None,
            **{k: v for k, v in rem[s].items() if k != "piece"},
            "features": features[s] if features is not None else [],
        })
    cavity = asm.cavity
    return {
        "mode": asm.options.kind,
        "wall_thickness": asm.options.wall,
        "unit": unit,
        # separate bodies get separate molds (mold.molds); checks run within each
        "molds": asm.groups.count if asm.groups is not None else 1,
        "pieces": per,
        "valid_pieces": sum(1 for p in per if p["watertight"] and p["volume"] > 0),
        "piece_overlaps": asm.overlaps,
        "removal_order": [r["piece"] for r in sorted((r for r in rem if r["removable"]), key=lambda r: r["order"])],
        # None in mill mode (parts are glued, not removed)
        "all_removable": all(r["removable"] for r in rem) if mold else None,
        "overlap_tolerance_volume": asm.overlap_tolerance,
        "carved": asm.carved,
        # built with a shell back: their flat back reached into the cast or another piece
        "shell_backs": asm.shell_backs,
        "contact_walls": None if walls is None else {
            "width": asm.width, "tried": asm.tried, "seam_edges": walls.seam_edges,
            "width_min": float(walls.widths.min()) if len(walls.widths) else None,
            "width_median": float(np.median(walls.widths)) if len(walls.widths) else None,
            "blocking_edges": int(walls.blocking_edges.sum()),
            # seam edges without a wall at either end (Eq. 4 fails for every wall,
            # the cast is in the rim's way or the seam bends): the pieces meet
            # along the seam line there (expect flash)
            "line_contact_edges": int(walls.line_edges.sum()) // 2,
            "line_contact_vertices": int((walls.widths == 0.0).sum()),
        },
        # the enclosed cavity against the deformed cast (manifold3d computes in float32)
        "cavity": cavity,
        "cavity_tolerance": CAVITY_TOLERANCE,
        "cavity_matches_cast": None if cavity is None else seals(cavity),
        "artifacts": artifacts,
    }


def print_report(pp: PrintStage, seg_stage: SegmentationStage, overhang_angle: float, unit: str,
                 files: list[str], frames: list[np.ndarray]) -> dict:
    """``report.json["print"]`` (and ``print/manifest.json``).

    ``files`` and ``frames`` give each part's file name and its vertices in
    the print frame.
    """
    seg = seg_stage.segmentation
    manifest = []
    for s, part in enumerate(pp.parts):
        Vm = frames[s]
        manifest.append({
            "id": s, "file": files[s], "segment_direction": seg.segment_directions[s].tolist(),
            "print_direction": pp.print_directions[s].tolist(),
            "transform": pp.transforms[s].tolist(),
            "overhang_area": float(pp.print_overhang[s]),
            "overhang_area_along_segment_direction": part.overhang_area,
            "watertight": part.watertight, "volume": part.volume,
            "valid": bool(part.watertight and part.volume > 0),
            "base_loops": part.base_loops, "fan_caps": part.fan_caps,
            "size": (Vm.max(0) - Vm.min(0)).tolist(),
        })
    return {
        "overhang_angle_deg": overhang_angle,
        "units": f"{unit}^2",
        "parts": manifest,
        "total_overhang_area": float(sum(r["overhang_area"] for r in manifest)),
        "best_single_orientation": {"direction": pp.best_direction.tolist(), "overhang_area": pp.best_overhang},
        "all_watertight": all(p.watertight for p in pp.parts),
        "all_valid": all(p.watertight and p.volume > 0 for p in pp.parts),
    }


def channels_report(ch: ChannelStage, unit: str) -> dict:
    """``report.json["channels"]``: the pour orientation, each channel and the pieces it crosses."""
    if ch.pour is None or ch.cut is None:
        return {"cut": False, "skipped": ch.skipped}
    mx = ch.pour.maxima
    return {
        "cut": True,
        "unit": unit,
        "pour_direction": ch.pour.up.tolist(),
        "orientations_compared": ch.pour.candidates,
        "air_traps": len(mx.vents),
        "sprue_length": ch.pour.sprue_length,
        "channels": [{"kind": c.kind, "mold": c.mold, "start": c.start.tolist(), "axis": c.axis.tolist(),
                      "length": c.length, "diameter": 2 * c.radius, "pieces": list(c.pieces)}
                     for c in ch.cut.channels],
        "vents_missing": ch.cut.blocked,
        "split_pieces": ch.cut.split,
    }


def piece_features(ch: ChannelStage | None, n_pieces: int, fs: FastenerStage | None = None) -> list[list[dict]]:
    """Per piece, the channels cut into it (``{"kind", "channel"}``), its flange
    lugs (``{"kind": "flange", "flange", "bolt_hole"}``) and its pins and
    sockets (``{"kind": "pin" or "socket", "key"}``)."""
    out: list[list[dict]] = [[] for _ in range(n_pieces)]
    if ch is not None and ch.cut is not None:
        for k, c in enumerate(ch.cut.channels):
            for s in c.pieces:
                out[s].append({"kind": c.kind, "channel": k})
    if fs is not None and fs.done is not None:
        for k, f in enumerate(fs.done.flanges):
            for s in f.pieces:
                out[s].append({"kind": "flange", "flange": k, "bolt_hole": f.bolt is not None})
        for k, key in enumerate(fs.done.keys):
            out[key.pin_piece].append({"kind": "pin", "key": k})
            out[key.socket_piece].append({"kind": "socket", "key": k})
    return out


def fasteners_report(fs: FastenerStage, unit: str) -> dict:
    """``report.json["fasteners"]``: flanges (lugs with a bolt hole) and keys, and
    every pair of neighbouring pieces with what it got and why not more."""
    if fs.done is None:
        return {"made": False, "skipped": fs.skipped}
    d = fs.done
    return {
        "made": True,
        "unit": unit,
        "clamping": "flanges",
        "flanges": [{"pieces": list(f.pieces), "center": f.center.tolist(), "normal": f.normal.tolist(),
                     "bolt_hole": None if f.bolt is None else f.bolt.tolist(),
                     "key": next((i for i, k in enumerate(d.keys) if k is f.key), None)} for f in d.flanges],
        "keys": [{"pin_piece": k.pin_piece, "socket_piece": k.socket_piece, "start": k.start.tolist(),
                  "axis": k.axis.tolist(), "length": k.length, "diameter": 2 * k.radius,
                  "clearance": k.clearance} for k in d.keys],
        "pairs": [{"pieces": r["pieces"], "seam_length": r["seam_length"], "flanges": r["flanges"],
                   "bolts": r["bolts"], "keys": r["keys"], "reason": r["reason"]} for r in d.walls],
        "taken_back": d.taken_back,
    }
