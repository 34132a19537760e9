"""One function per pipeline stage, each returning a typed result.

Face sets (Sec. 4, 4.1, 4.2) -> segmentation (Sec. 5) -> deformation (Sec. 6)
-> pieces (Sec. 8.1, 8.2; print parts Sec. 8.5). A stage takes the cleaned
mesh, the job's :class:`pipeline.options.StageOptions` and the results of
the stages before it; it writes nothing (:mod:`pipeline.export` does).
Algorithms run on the unit-cube mesh; deformed surfaces and pieces are
returned in input units.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from deform.deformation import Deformation, deform_segments
from deform.tilt import Tilts, tilt_directions
from mold.assembly import Assembly, AssemblyOptions, PieceKind, build_assembly
from mold.certify import Deviation, Reason, Verdict, certify, deviation
from mold.channels import ChannelOptions, CutChannels, clearance, cut_channels
from mold.flanges import Flanged, FlangeOptions, add_flanges
from mold.keys import PIN_REACH, KeyOptions
from mold.molds import one_mold
from mold.pieces import machine_transform
from mold.pour import PourChoice, choose_pour
from mold.printparts import PrintPart, best_single_orientation, print_part
from pipeline.artifacts import compact
from pipeline.inputs import RELAX_DEPTH_SHARE, Inputs
from pipeline.meshio import CleanMesh
from pipeline.options import ChannelSizes, FastenerSizes, StageOptions
from pipeline.params import UNIT_TO_M
from segment.ambient import accessibility
from segment.buildvolume import trim_face_sets
from segment.constraints import check_feasible, restrict_facesets
from segment.directions import fibonacci_sphere
from segment.facesets import FaceSets, compute_face_sets
from segment.geometry import FaceGraph, face_graph
from segment.segments import Segmentation, segment_mesh
from segment.visibility import Accessibility, drop_blocked

Progress = Callable[[str, float, str], None]

#: Directions tried for each printed part's least-support orientation.
PRINT_ORIENTATIONS = 600


def no_progress(stage: str, fraction: float, message: str) -> None:
    return None


@dataclass
class FaceSetStage:
    """Face sets of the unit-cube mesh, trimmed and restricted by the job's constraints.

    Attributes
    ----------
    facesets : FaceSets
    timings_s : dict
        ``facesets`` (trimming included), ``build_volume`` and
        ``accessibility`` seconds.
    accessibility : Accessibility or None
        Memberships taken out because their ray along the label's direction
        hits the surface (mold pieces are pulled off; None otherwise).
    """

    facesets: FaceSets
    timings_s: dict = field(default_factory=dict)
    accessibility: Accessibility | None = None


@dataclass
class SegmentationStage:
    """The labeling and what the report needs of it.

    Attributes
    ----------
    segmentation : Segmentation
    graph : FaceGraph
        Dual graph of the mesh.
    accessibility : (m,) float64 or None
        Ambient accessibility per face (hidden seams only).
    timings_s : dict
        ``segment`` (and ``ambient_occlusion``) seconds.
    """

    segmentation: Segmentation
    graph: FaceGraph
    accessibility: np.ndarray | None
    timings_s: dict = field(default_factory=dict)


@dataclass
class DeformationStage:
    """The deformed surface (Sec. 6) in input units.

    Attributes
    ----------
    deformation : Deformation
        Unit-cube result with per-segment numbers.
    V : (k, 3) float64
        Deformed vertices in input units, unreferenced ones dropped.
    F : (f, 3) int64
        Deformed faces (remeshed, Sec. 6.4) indexing ``V``; face i is in
        segment ``deformation.segment_of_face[i]``.
    deviation : Deviation
        Two-sided Hausdorff distance between input and cast
        (:func:`mold.certify.deviation`; the verdict reuses it).
    timings_s : dict
    tilts : Tilts or None
        Segment directions tilted so that every face faces its direction
        (:func:`deform.tilt.tilt_directions`); the pieces use them.
    """

    deformation: Deformation
    V: np.ndarray
    F: np.ndarray
    deviation: Deviation
    timings_s: dict = field(default_factory=dict)
    tilts: Tilts | None = None


@dataclass
class PrintStage:
    """Printed parts (Sec. 8.5), each in its least-support orientation.

    Attributes
    ----------
    parts : list of PrintPart
        One per segment, world frame, input units.
    print_directions : (S, 3) float64
        Chosen print direction of each part.
    print_overhang : (S,) float64
        Support area in that orientation, input units squared.
    transforms : list of (4, 4) float64
        World to print frame (print direction +Z, min corner at 0).
    best_direction : (3,) float64
        Best single orientation of the whole model.
    best_overhang : float
        Its support area.
    timings_s : dict
    """

    parts: list[PrintPart]
    print_directions: np.ndarray
    print_overhang: np.ndarray
    transforms: list[np.ndarray]
    best_direction: np.ndarray
    best_overhang: float
    timings_s: dict = field(default_factory=dict)


def run_facesets(mesh: CleanMesh, opts: StageOptions, inputs: Inputs, seed: int,
                 progress: Progress = no_progress) -> FaceSetStage:
    """Face sets of every sampled direction, trimmed to the build box and
    restricted by the no-deformation regions.

    Raises
    ------
    segment.constraints.InfeasibleConstraints
        No labeling satisfies the no-seam and no-deformation regions.
    """
    V, F = mesh.V_unit, mesh.F
    timings: dict[str, float] = {}
    t = time.perf_counter()
    fso = opts.facesets
    if opts.fabrication.deform:  # relaxation may ask of the deformation only what the tolerance allows
        fso = replace(fso, max_depth=RELAX_DEPTH_SHARE * inputs.max_deviation / mesh.scale)
    fs = compute_face_sets(V, F, fso, rng=np.random.default_rng(seed), progress=progress)
    if inputs.box is not None:
        t2 = time.perf_counter()
        fs = trim_face_sets(V, F, fs, inputs.box)
        timings["build_volume"] = time.perf_counter() - t2
    acc = None
    if opts.accessibility == "exclude":  # a piece pulled along d must not run into the cast
        t2 = time.perf_counter()
        progress("facesets", 1.0, "global accessibility")
        fs, acc = drop_blocked(V, F, fs, fso.max_depth if np.isfinite(fso.max_depth) else 0.0)
        timings["accessibility"] = time.perf_counter() - t2
    timings["facesets"] = time.perf_counter() - t
    if inputs.no_deform is not None:
        fs = restrict_facesets(fs, inputs.no_deform)
    if inputs.no_seam is not None or inputs.no_deform is not None:
        check_feasible(fs, face_graph(F), len(F), inputs.no_seam, inputs.no_deform,
                       {"no_seam": inputs.seam_regions, "no_deform": inputs.deform_regions})
    return FaceSetStage(fs, timings, acc)


def run_segmentation(mesh: CleanMesh, fs: FaceSets, opts: StageOptions, inputs: Inputs, *, seed: int,
                     seam_cost: str, ao_rays: int, hidden_power: float,
                     progress: Progress = no_progress, labels0: np.ndarray | None = None) -> SegmentationStage:
    """Alpha-expansion labeling (Sec. 5.2) split into segments.

    ``seam_cost="hidden"`` weighs every seam edge by its faces' ambient
    accessibility to the power ``hidden_power`` (``ao_rays`` rays per face).
    ``labels0`` (a labeling over the same face sets) warm-starts the optimizer.
    """
    V, F = mesh.V_unit, mesh.F
    timings: dict[str, float] = {}
    t = time.perf_counter()
    g = face_graph(F)
    edge_weight = acc = None
    if seam_cost == "hidden":
        progress("segment", 0.0, "ambient occlusion")
        acc = accessibility(V, F, ao_rays, np.random.default_rng(seed))
        edge_weight = (0.5 * (acc[g.dual_i] + acc[g.dual_j])) ** hidden_power
        timings["ambient_occlusion"] = time.perf_counter() - t
    seg = segment_mesh(V, F, fs, opts.energy, opts.expansion, progress=progress, no_seam=inputs.no_seam,
                       previous=inputs.previous if labels0 is None else None, labels0=labels0,
                       edge_weight=edge_weight, graph=g)
    timings["segment"] = time.perf_counter() - t
    return SegmentationStage(seg, g, acc, timings)


def run_deformation(mesh: CleanMesh, seg: Segmentation, opts: StageOptions, inputs: Inputs,
                    progress: Progress = no_progress, memo: dict | None = None) -> DeformationStage:
    """Constrained ARAP per segment, residual remeshing and the height-field check (Sec. 6).

    Remeshing fills a hole only within the deviation tolerance of the input.
    ``memo``: segments deformed before on this mesh
    (:func:`deform.deformation.deform_segments`)."""
    t = time.perf_counter()
    dfm = deform_segments(mesh.V_unit, mesh.F, seg.segment_of_face, seg.segment_directions, opts.arap,
                          progress=progress, fixed_faces=inputs.no_deform,
                          max_fill_distance=inputs.max_deviation / mesh.scale, workers=opts.expansion.workers,
                          memo=memo)
    Vd = mesh.to_input(dfm.V)
    Vc, Fc = compact(Vd, dfm.F)
    dev = deviation(mesh.V, mesh.F, Vd, dfm.F, moved=True)
    tilts = tilt_directions(Vc, Fc, dfm.segment_of_face, seg.segment_directions)
    return DeformationStage(dfm, Vc, Fc, dev, {"deform": time.perf_counter() - t}, tilts)


def run_pieces(mesh: CleanMesh, seg: Segmentation, dfm: DeformationStage, opts: StageOptions,
               wall_thickness: float | None, contact_width: float | None,
               progress: Progress = no_progress) -> Assembly:
    """Mold pieces or milled parts of the deformed surface, with their checks (Sec. 8.1, 8.2);
    mold pieces around the cavity, the cast scaled by ``opts.cavity_scale``."""
    fab = opts.fabrication
    V = cavity_surface(dfm.V, opts.cavity_scale)
    diag = float(np.linalg.norm(V.max(0) - V.min(0)))
    kind: PieceKind = "mold" if fab.pieces == "mold" else "mill"
    aopts = AssemblyOptions(kind=kind, wall=fab.extent(wall_thickness, diag), contact_width=contact_width,
                            back=opts.piece_back, workers=opts.expansion.workers)
    return build_assembly(V, dfm.F, dfm.deformation.segment_of_face, seg.segment_directions, aopts,
                          cast_closed=bool(mesh.watertight), progress=progress)


def cavity_surface(V: np.ndarray, scale: float) -> np.ndarray:
    """(n, 3) float64: the cast's vertices V scaled by ``scale`` about their bounding-box
    centre (the mold's cavity for a material that shrinks by ``scale - 1``)."""
    if scale == 1.0:
        return V
    c = 0.5 * (V.min(0) + V.max(0))
    return c + scale * (V - c)


@dataclass
class ChannelStage:
    """Pour orientation and the channels cut into the mold pieces.

    Attributes
    ----------
    pour : PourChoice or None
        None when skipped.
    cut : CutChannels or None
        None when skipped.
    skipped : str or None
        Why no channel was cut.
    timings_s : dict
    """

    pour: PourChoice | None
    cut: CutChannels | None
    skipped: str | None
    timings_s: dict


#: Channels are skipped when the sprue is wider than this share of the cast's smallest side.
SPRUE_MAX_SHARE = 1.0 / 3.0


def run_channels(dfm: DeformationStage, asm: Assembly, unit: str, channels: ChannelSizes,
                 progress: Progress = no_progress, cavity_scale: float = 1.0) -> ChannelStage:
    """Choose the pour orientation and cut sprue and vents (:mod:`mold.pour`,
    :mod:`mold.channels`) into the pieces around the cavity (the cast scaled by
    ``cavity_scale``)."""
    t = time.perf_counter()
    mm = 1.0 / (UNIT_TO_M[unit] * 1000.0)  # input units per mm
    side = float(np.ptp(dfm.V, axis=0).min())
    sprue = channels.sprue_diameter * mm
    if sprue > SPRUE_MAX_SHARE * side:
        why = (f"a {channels.sprue_diameter:g} mm sprue is wider than a third of the cast's smallest side "
               f"({side:.4g} {unit}): no channels cut; give the input's unit or a target_size")
        return ChannelStage(None, None, why, {"channels": time.perf_counter() - t})
    if asm.cavity is None:  # build_assembly checks the cavity only of closed casts
        why = ("the cast is not a closed surface (the input has holes, or the deformation opened it): it encloses "
               "no cavity to fill, so no channels were cut")
        return ChannelStage(None, None, why, {"channels": time.perf_counter() - t})
    progress("channels", 0.0, "pour orientation")
    V = cavity_surface(dfm.V, cavity_scale)
    pour = choose_pour(V, dfm.F, np.concatenate([p.V for p in asm.solids]), channels.vent_persistence * mm,
                       up=None if channels.pour_direction is None else np.asarray(channels.pour_direction))
    progress("channels", 0.3, f"{len(pour.maxima.tops)} sprue(s), {len(pour.maxima.vents)} vent(s)")
    cut = cut_channels(asm.solids, V, dfm.F, asm.groups or one_mold(len(dfm.F), len(asm.solids)), pour,
                       ChannelOptions(sprue, channels.funnel_diameter * mm, channels.vent_diameter * mm))
    progress("channels", 1.0, f"{len(cut.channels)} channels cut")
    return ChannelStage(pour, cut, None, {"channels": time.perf_counter() - t})


#: Flange lugs, mm: thickness of each, reach out from the wall's rim, length
#: along the seam, and the seam length per flange wanted.
FLANGE_MM = {"thickness": 4.0, "width": 10.0, "length": 16.0, "spacing": 60.0}


#: Flanges and keys are skipped when a flange (or a pin) is longer than this share of the cast's longest side.
FASTENER_MAX_SHARE = 0.75


@dataclass
class FastenerStage:
    """Flanges and keys on the mold pieces (:mod:`mold.flanges`).

    Attributes
    ----------
    done : Flanged or None
        None when skipped.
    skipped : str or None
    timings_s : dict
    """

    done: Flanged | None
    skipped: str | None
    timings_s: dict


def run_fasteners(dfm: DeformationStage, seg: Segmentation, asm: Assembly, unit: str, sizes: FastenerSizes,
                  channels: CutChannels | None, progress: Progress = no_progress,
                  cavity_scale: float = 1.0) -> FastenerStage:
    """Flanges with bolt holes and keys between the pieces, clear of the channels."""
    t = time.perf_counter()
    if asm.cavity is None or asm.walls is None:
        why = "the cast is not a closed surface: no flanges or keys were made"
        return FastenerStage(None, why, {"fasteners": time.perf_counter() - t})
    mm = 1.0 / (UNIT_TO_M[unit] * 1000.0)
    side = float(np.ptp(dfm.V, axis=0).max())  # a flat cast still takes lugs along its rim
    size, what = ((FLANGE_MM["length"], "flange") if sizes.flanges
                  else (PIN_REACH * 2 * sizes.key_diameter, "key"))
    if size * mm > FASTENER_MAX_SHARE * side:
        why = (f"a {size:g} mm {what} is longer than 3/4 of the cast's longest side ({side:.4g} {unit}): "
               "no flanges or keys were made; give the input's unit or a target_size")
        return FastenerStage(None, why, {"fasteners": time.perf_counter() - t})
    progress("fasteners", 0.0, "flanges and keys")
    flange = (FlangeOptions(bolt_diameter=sizes.bolt_diameter * mm, **{k: v * mm for k, v in FLANGE_MM.items()})
              if sizes.flanges else None)
    keys = KeyOptions(sizes.key_diameter * mm, sizes.key_clearance * mm) if sizes.keys else None
    order = [r["order"] for r in asm.removal]
    done = add_flanges(asm.solids, cavity_surface(dfm.V, cavity_scale), dfm.F, dfm.deformation.segment_of_face,
                       seg.segment_directions, asm.walls, asm.groups or one_mold(len(dfm.F), len(asm.solids)),
                       order, flange, keys,
                       None if channels is None else [clearance(c, 2.0 * float(np.linalg.norm(np.ptp(dfm.V, axis=0))))
                                                      for c in channels.channels],
                       lambda f, msg: progress("fasteners", 0.95 * f, msg),
                       None if channels is None else [(c.mold, p) for c, p in zip(channels.channels, channels.plugs,
                                                                                   strict=True)])
    progress("fasteners", 1.0, f"{len(done.flanges)} flanges, {len(done.keys)} keys")
    return FastenerStage(done, None, {"fasteners": time.perf_counter() - t})


def run_print_parts(mesh: CleanMesh, seg: Segmentation, overhang_angle: float, seed: int,
                    progress: Progress = no_progress) -> PrintStage:
    """Close each segment with planar bases (Sec. 8.5) and orient it for least support.

    Each part is printed in the orientation (its segment direction or any of
    :data:`PRINT_ORIENTATIONS` others) that needs the least support.
    """
    t = time.perf_counter()
    cos_hang = float(np.cos(np.radians(overhang_angle)))
    diag = float(np.linalg.norm(mesh.V.max(0) - mesh.V.min(0)))
    plate_tol = 1e-3 * diag
    dirs = np.concatenate([fibonacci_sphere(PRINT_ORIENTATIONS, np.random.default_rng(seed)), seg.segment_directions])
    best_d, best_a = best_single_orientation(mesh.V, mesh.F, cos_hang, plate_tol, dirs)
    parts, pdirs, pareas, transforms = [], [], [], []
    for s in range(seg.n_segments):
        d = seg.segment_directions[s]
        part = print_part(mesh.V, mesh.F[seg.segment_of_face == s], d, cos_hang, plate_tol)
        pd, pa = best_single_orientation(part.V, part.F, cos_hang, plate_tol, np.concatenate([d[None], dirs]))
        parts.append(part)
        pdirs.append(pd)
        pareas.append(pa)
        transforms.append(machine_transform(pd, part.V))
        progress("print", (s + 1) / seg.n_segments, f"part {s + 1}/{seg.n_segments}")
    return PrintStage(parts, np.array(pdirs).reshape(-1, 3), np.array(pareas, dtype=np.float64), transforms,
                      best_d, best_a, {"print": time.perf_counter() - t})


def run_certify(mesh: CleanMesh, seg: Segmentation, dfm: DeformationStage | None, pieces: Assembly | None,
                prints: PrintStage | None, opts: StageOptions, max_deviation: float,
                channels: CutChannels | None = None, keys: list | None = None) -> Verdict:
    """The verdict on the outputs (:func:`mold.certify.certify`); print parts are
    checked for being closed (they are the input, undeformed)."""
    if prints is not None:
        reasons = [Reason("watertight", f"printed part {s} is not a closed surface", {"piece": s})
                   for s, p in enumerate(prints.parts) if not p.watertight]
        reasons += [Reason("volume", f"printed part {s} is inside out (volume {p.volume:.4g}): its surface closes "
                           "around the outside, so it cannot be printed as it is", {"piece": s})
                    for s, p in enumerate(prints.parts) if p.watertight and p.volume <= 0]
        return Verdict(not reasons, reasons, {"parts": len(prints.parts),
                                              "volumes": [p.volume for p in prints.parts]})
    fab = opts.fabrication
    assert dfm is not None
    kind: PieceKind = "mold" if fab.pieces == "mold" else "mill"
    return certify(mesh.V, mesh.F, dfm.V, dfm.F, dfm.deformation.segment_of_face, seg.segment_directions,
                   None if pieces is None else pieces.solids, kind, max_deviation, bool(mesh.watertight),
                   measured_deviation=dfm.deviation, channels=channels,
                   cavity=cavity_surface(dfm.V, opts.cavity_scale), keys=keys)
