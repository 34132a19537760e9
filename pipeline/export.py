"""Files a job writes: meshes, labels, pieces (STL, 3MF, GLB), manifests, viewer data.

Everything is written in input units. ``mill/`` holds each piece in its
machine frame (tool axis +Z, stock corner at the origin); ``preview.glb`` is
in metres, Y up, as glTF requires.
"""

from __future__ import annotations

import json
import os

import numpy as np
import trimesh

from mold.assembly import Assembly
from mold.pieces import machine_transform
from mold.toolreach import tool_reach
from pipeline.artifacts import artifact_entry, segment_colors
from pipeline.fabrication import Fabrication
from pipeline.meshio import CleanMesh, write_json, write_ply
from pipeline.params import UNIT_TO_M
from pipeline.stages import DeformationStage, PrintStage, SegmentationStage
from pipeline.threemf import Item3mf, Object3mf, write_3mf
from pipeline.viewerdata import write_viewer_data
from segment.facesets import FaceSets

#: glTF is Y up: a rotation of -90 degrees about X.
_YUP = np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]], dtype=float)


def write_facesets(out_dir: str, fs: FaceSets, summary: dict) -> None:
    """``facesets.npz`` (directions, CSR members, marks) and ``facesets.json``."""
    np.savez_compressed(
        os.path.join(out_dir, "facesets.npz"),
        directions=fs.label_directions,
        members_indptr=fs.members_indptr,
        members=fs.members,
        marked=fs.marked,
    )
    write_json(os.path.join(out_dir, "facesets.json"), summary)


def write_segmentation(out_dir: str, mesh: CleanMesh, stage: SegmentationStage, labels: dict) -> None:
    """``labels.json`` and ``segments.ply`` (faces coloured by segment)."""
    seg = stage.segmentation
    write_json(os.path.join(out_dir, "labels.json"), labels)
    write_ply(os.path.join(out_dir, "segments.ply"), mesh.V, mesh.F,
              segment_colors(seg.n_segments)[seg.segment_of_face])


def write_deformation(out_dir: str, dfm: DeformationStage, labels: dict) -> None:
    """``deformed.ply`` and ``deformed_labels.json``."""
    write_ply(os.path.join(out_dir, "deformed.ply"), dfm.V, dfm.F)
    write_json(os.path.join(out_dir, "deformed_labels.json"), labels)


def _as_file_mesh(V: np.ndarray, F: np.ndarray) -> trimesh.Trimesh:
    """A solid as files store it: coincident vertices merged and the triangles
    that merging collapses (walls of width 0 at line contacts) dropped, so
    that a slicer reading positions only sees a closed surface."""
    U, inv = np.unique(np.asarray(V, dtype=np.float32), axis=0, return_inverse=True)
    G = inv.reshape(-1)[F]
    keep = (G[:, 0] != G[:, 1]) & (G[:, 1] != G[:, 2]) & (G[:, 0] != G[:, 2])
    return trimesh.Trimesh(U.astype(np.float64), G[keep], process=False)


def write_pieces(out_dir: str, asm: Assembly, dfm: DeformationStage, segment_directions: np.ndarray,
                 fab: Fabrication, unit: str, frames: np.ndarray | None, features: list[list[dict]] | None = None,
                 pour_up: np.ndarray | None = None) -> list[dict]:
    """Every piece as STL (world and machine frame), ``assembly.3mf``,
    ``preview.glb``, ``mill/manifest.json`` and, for several molds,
    ``molds/mold_GG.3mf`` (:func:`write_molds`); with ``pour_up`` also
    ``assembly_pour.3mf``, the mold as it stands while it is filled.

    Parameters
    ----------
    segment_directions : (S, 3) float64
    frames : (S, 3, 3) float64 or None
        Build frame of each piece's face set (rows u, v, d), which fixes the
        machine X axis; None for any axis orthogonal to the tool.
    features : list of list of dict, optional
        Per piece, the channels cut into it (listed in the manifest).
    pour_up : (3,) float64, optional
        The pour orientation's up direction.

    Returns
    -------
    list of dict
        ``{"name", "size", "sha256"}`` of every file written, pieces first.
    """
    D = segment_directions
    pieces_dir, mill_dir = os.path.join(out_dir, "pieces"), os.path.join(out_dir, "mill")
    os.makedirs(pieces_dir, exist_ok=True)
    os.makedirs(mill_dir, exist_ok=True)
    colors = segment_colors(len(asm.solids))
    objects, preview, manifest = [], trimesh.Scene(), []
    for s, p in enumerate(asm.solids):
        tm = _as_file_mesh(p.V, p.F)
        name = f"piece_{s:02d}.stl"
        tm.export(os.path.join(pieces_dir, name))
        tool = fab.tool_side * D[s]
        T = piece_transform(p, tool, frames, s)
        tm_m = tm.copy()
        tm_m.apply_transform(T)
        tm_m.export(os.path.join(mill_dir, name))
        lo, hi = tm_m.vertices.min(0), tm_m.vertices.max(0)
        reach = tool_reach(np.asarray(tm_m.vertices), np.asarray(tm_m.faces, dtype=np.int64))
        manifest.append({
            "piece": s, "mold": int(asm.groups.segment[s]) if asm.groups is not None else 0,
            "file": f"mill/{name}", "stock_size": (hi - lo).tolist(), "cut_depth": float(hi[2] - lo[2]),
            "origin": "the stock's min corner is (0, 0, 0); +Z is the tool axis, the stock's top at z = stock_size[2]",
            "milled_depth": reach.cut_depth, "base_thickness": reach.base_thickness,
            "min_concave_radius": reach.min_concave_radius, "sharp_concave_edges": reach.sharp_concave_edges,
            "steepest_wall_deg": reach.steepest_wall_deg,
            "direction_world": D[s].tolist(), "tool_axis_world": tool.tolist(), "transform": T.tolist(), "unit": unit,
            "features": features[s] if features is not None else [],
        })
        objects.append(Object3mf(f"piece_{s:02d}", tm.vertices, tm.faces))
        pv = tm.copy()
        pv.apply_scale(UNIT_TO_M[unit])
        pv.apply_transform(_YUP)
        pv.visual.face_colors = np.r_[colors[s], 255]
        preview.add_geometry(pv, node_name=f"piece_{s:02d}", geom_name=f"piece_{s:02d}")
    objects.append(Object3mf("cast", dfm.V, dfm.F))
    with open(os.path.join(mill_dir, "manifest.json"), "w") as fh:
        json.dump({"unit": unit, "pieces": manifest}, fh, indent=1)
    write_3mf(os.path.join(out_dir, "assembly.3mf"), objects, _placed(objects, np.eye(4)), unit)
    extra = []
    if pour_up is not None:
        T = machine_transform(pour_up, np.concatenate([p.V for p in asm.solids]))
        write_3mf(os.path.join(out_dir, "assembly_pour.3mf"), objects, _placed(objects, T), unit)
        extra.append("assembly_pour.3mf")
    preview.export(os.path.join(out_dir, "preview.glb"))
    molds = write_molds(out_dir, asm, dfm, unit)
    names = [f"{root}/{f}" for root in ("pieces", "mill") for f in sorted(os.listdir(os.path.join(out_dir, root)))]
    return [artifact_entry(out_dir, n) for n in [*names, "assembly.3mf", *extra, "preview.glb", *molds]]


def write_molds(out_dir: str, asm: Assembly, dfm: DeformationStage, unit: str) -> list[str]:
    """With separate molds (several bodies, :mod:`mold.molds`): ``molds/mold_GG.3mf``
    per mold, its pieces and its cast, so that each mold opens on its own.

    Returns
    -------
    list of str
        The files written, relative to ``out_dir`` (none for one mold).
    """
    g = asm.groups
    if g is None or g.count < 2:
        return []
    os.makedirs(os.path.join(out_dir, "molds"), exist_ok=True)
    names = []
    for k in range(g.count):
        objects = []
        for s in g.pieces_of(k):
            p = asm.solids[s]
            tm = _as_file_mesh(p.V, p.F)
            objects.append(Object3mf(f"piece_{s:02d}", tm.vertices, tm.faces))
        cast = trimesh.Trimesh(dfm.V, dfm.F[g.faces_of(k)], process=False)
        cast.remove_unreferenced_vertices()
        objects.append(Object3mf("cast", cast.vertices, cast.faces))
        names.append(f"molds/mold_{k:02d}.3mf")
        write_3mf(os.path.join(out_dir, names[-1]), objects, _placed(objects, np.eye(4)), unit)
    return names


def _placed(objects: list[Object3mf], T: np.ndarray) -> list[Item3mf]:
    """A build item per object, each placed by the 4x4 transform ``T``."""
    return [Item3mf(k, o.name, T) for k, o in enumerate(objects)]


def piece_transform(solid, tool: np.ndarray, frames: np.ndarray | None, s: int) -> np.ndarray:
    """4x4 machine frame of piece ``s``: tool axis to +Z, its build frame's u to X, min corner at 0."""
    return machine_transform(tool, solid.V, None if frames is None else frames[s][0])


def stock_sizes(asm: Assembly, segment_directions: np.ndarray, fab: Fabrication,
                frames: np.ndarray | None) -> np.ndarray:
    """(P, 3) float64: each piece's extent in its machine frame (``mill/manifest.json``'s ``stock_size``)."""
    out = np.zeros((len(asm.solids), 3))
    for s, p in enumerate(asm.solids):
        T = piece_transform(p, fab.tool_side * segment_directions[s], frames, s)
        W = p.V @ T[:3, :3].T
        out[s] = W.max(0) - W.min(0)
    return out


def write_print_parts(out_dir: str, pp: PrintStage) -> tuple[list[str], list[np.ndarray]]:
    """``print/part_NN.stl`` in the print frame (print direction +Z, min corner at 0).

    Returns
    -------
    files : list of str
        Each part's file, relative to ``out_dir``.
    frames : list of (n_s, 3) float64
        Each part's vertices in its print frame.
    """
    os.makedirs(os.path.join(out_dir, "print"), exist_ok=True)
    files, frames = [], []
    for s, (part, T) in enumerate(zip(pp.parts, pp.transforms, strict=True)):
        Vm = part.V @ T[:3, :3].T + T[:3, 3]
        name = f"print/part_{s:02d}.stl"
        trimesh.Trimesh(Vm, part.F, process=False).export(os.path.join(out_dir, name))
        files.append(name)
        frames.append(Vm)
    return files, frames


def input_up_axis(fmt: str) -> str:
    """The up axis a file format implies: glTF is Y up by its specification; the
    CAD and print formats (STL, 3MF, PLY, OFF) and OBJ are taken as Z up."""
    return "y" if fmt in ("glb", "gltf") else "z"


def write_viewer(out_dir: str, mesh: CleanMesh, seg_stage: SegmentationStage, dfm: DeformationStage | None,
                 unit: str, no_seam: np.ndarray | None, no_deform: np.ndarray | None) -> None:
    """The browser viewer's arrays (``viewer.bin`` / ``viewer.json``, see :mod:`pipeline.viewerdata`)."""
    seg = seg_stage.segmentation
    kw = {}
    if dfm is not None:
        kw = {"V_deformed": mesh.to_input(dfm.deformation.V), "F_deformed": dfm.deformation.F,
                  "segment_deformed": dfm.deformation.segment_of_face}
    write_viewer_data(out_dir, mesh.V, mesh.F, seg.segment_of_face, seg.segment_directions,
                      segment_colors(seg.n_segments), unit, UNIT_TO_M[unit],
                      no_seam=no_seam, no_deform=no_deform, input_up=input_up_axis(mesh.format), **kw)
