"""The pieces of a deformed segmentation, built and checked (Sec. 8.1, 8.2).

Mold pieces (``kind="mold"``): each segment with its contact walls swept
along +d to a planar back ``wall`` beyond its highest point
(:func:`mold.pieces.sweep_solid`, :func:`mold.pieces.contact_walls`). The
contact width starts at a fifth of the wall and is halved (up to three times)
while pieces overlap or lose their removability; ties keep the wider walls.
Milled parts (``kind="mill"``): each segment swept along -d down to a flat
base; they are glued, never pulled apart, so removal does not apply.

Every result is checked from its solids: watertightness and volume per
piece, pairwise overlap volumes and overlap with the cast by manifold3d
booleans, the enclosed cavity against the cast (mold, closed cast) and the
removal order (:func:`mold.removal.removal_table`, exact). Where pieces
overlap or block each other, a piece whose planar back reaches into the
cast or another piece may take a shell back instead (constant thickness
along d, decided per piece: a flat back only where it clears), and then
they are carved along a removal order (:mod:`mold.sequence`) and
checked again. Separate bodies
get separate molds (:mod:`mold.molds`): every check runs within a mold.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from mold.molds import MoldGroups, cast_overlaps, cavity_by_mold, mold_casts, mold_groups, open_casts
from mold.pieces import (
    OVERLAP_TOLERANCE,
    ContactWalls,
    PieceBack,
    Solid,
    SweepBack,
    WallPlan,
    contact_walls,
    overlap_volumes,
    rim_clearance,
    seals,
    solid_checks,
    sweep_solid,
    to_manifold,
    wall_plan,
)
from mold.removal import RemovalTable, cast_faces, removal_table
from mold.sequence import carve_sequence

PieceKind = Literal["mold", "mill"]
Progress = Callable[[str, float, str], None]

#: Default contact width as a fraction of the wall, then halved this many times.
CONTACT_FRACTION, CONTACT_HALVINGS = 0.2, 4


@dataclass(frozen=True)
class AssemblyOptions:
    """How the pieces are built.

    Attributes
    ----------
    kind : {"mold", "mill"}
        Mold pieces behind the surface along +d, or milled parts along -d.
    wall : float
        Extent beyond the surface along the piece's axis, input units: the
        mold wall, or the milled part's base.
    contact_width : float or None
        mold: the contact walls' width, input units (default None: a fifth
        of ``wall``, halved while pieces overlap or get blocked).
    back : {"plane", "shell", "mixed"}
        mold: the piece is its patch swept to a plane ``wall`` beyond its
        highest point (plane: a block, Sec. 8.1), or swept ``wall`` along +d
        (shell); mixed (default): planar, and a shell for a piece whose
        planar back reaches into the cast or another piece where that ranks
        better (:func:`_shell_backs`). Milled parts always get a flat base.
    workers : int
        Threads of the removal test (default 2); the pieces do not depend on it.
    """

    kind: PieceKind
    wall: float
    contact_width: float | None = None
    back: PieceBack = "mixed"
    workers: int = 2


@dataclass
class Assembly:
    """Pieces and what was measured on them (input units).

    Attributes
    ----------
    solids : list of Solid
        One watertight solid per segment, in segment order.
    overlaps : list of dict
        ``{"pieces": [i, j], "volume": v}`` for every pair overlapping by
        more than ``overlap_tolerance``.
    removal : list of dict
        Per piece: removable, order, blocked_by_cast, blocked_by (exact
        test, :func:`mold.removal.removal_table`); every value
        None in mill mode.
    walls : ContactWalls or None
        The contact walls used (mold).
    width : float or None
        Their width.
    tried : list of dict
        Each width tried: ``width``, ``overlaps``, ``removable`` (counts).
    checks : list of dict
        Per piece: ``watertight``, ``volume``.
    manifold_status : list of str
        manifold3d's status of each solid ("NoError" when valid).
    cast_overlap : list of float
        Overlap volume of each piece with the cast (empty for an open cast).
    cavity : dict or None
        :func:`mold.pieces.cavity_check` (mold with a closed cast).
    overlap_tolerance : float
        Overlap volume counted as touching.
    carved : list of dict
        ``{"piece": j, "by": k, "volume": v}`` per carve: j gave k's path the
        volume v (:func:`mold.sequence.carve_sequence`).
    groups : MoldGroups or None
        The separate molds of separate bodies (:mod:`mold.molds`); pieces of
        different molds are never checked against each other.
    shell_backs : list of int
        Pieces built with a shell back instead of a planar one because their
        planar back reached into the cast or another piece (:func:`_shell_backs`).
    """

    options: AssemblyOptions
    solids: list[Solid]
    overlaps: list[dict]
    removal: list[dict]
    walls: ContactWalls | None
    width: float | None
    tried: list[dict]
    checks: list[dict]
    manifold_status: list[str]
    cast_overlap: list[float]
    cavity: dict | None
    overlap_tolerance: float
    carved: list = field(default_factory=list)
    groups: MoldGroups | None = None
    shell_backs: list[int] = field(default_factory=list)


@dataclass(frozen=True)
class _Scene:
    """What every set of pieces is checked against: the cast (``casts``: per
    mold, :func:`mold.molds.mold_casts`; ``targets``: its faces prepared for
    the removal test once), its molds, the scene's scale and the threads."""

    diag: float
    cast: Solid
    cast_closed: bool
    groups: MoldGroups
    casts: list
    targets: dict
    workers: int


def _removal(solids, D, scene: _Scene, overlapping: list, before: RemovalTable | None = None,
             same: np.ndarray | None = None) -> tuple[list[dict], RemovalTable]:
    """Per piece: ``removable``, ``order``, ``blocked_by_cast``, ``blocked_by``
    from the exact test (:func:`mold.removal.removal_table`), each piece in its
    own mold, and the table (``before``, ``same``: the table of the pieces
    flagged unchanged, whose pairs are not tested again)."""
    g = scene.groups
    t = removal_table(solids, D, scene.cast.V, scene.cast.F, scene.cast_closed, scene.diag, overlapping,
                      molds=(g.segment, g.face), workers=scene.workers, casts=scene.targets, before=before,
                      same=same)
    return [{"piece": i, "removable": i in t.order, "order": t.order.index(i) if i in t.order else None,
             "blocked_by_cast": bool(t.by_cast[i]), "blocked_by": np.flatnonzero(t.blocked[i]).tolist()}
            for i in range(len(solids))], t


def _pieces(V, F, segment_of_face, D, options: AssemblyOptions, width: float | None, scene: _Scene,
            plan: WallPlan | None = None) -> dict:
    """Solids, overlaps and removal for one contact width (None: milled parts)."""
    S = len(D)
    walls = None if width is None else contact_walls(V, F, segment_of_face, D, width, plan=plan)
    if walls is not None:
        back: SweepBack = "shell" if options.back == "shell" else "plane"
        solids = [sweep_solid(walls.patch_V[s], walls.patch_faces[s], D[s], options.wall, back) for s in range(S)]
    else:
        solids = [sweep_solid(V, F[segment_of_face == s], -D[s], options.wall) for s in range(S)]
    return {"width": width, "walls": walls, **_checked(solids, D, options, scene)}


def _checked(solids: list[Solid], D, options: AssemblyOptions, scene: _Scene, before: dict | None = None) -> dict:
    """Overlaps and removal of a set of solids, within each mold; the manifolds
    and overlaps of the pieces that are the same objects as in ``before``
    (a result of this function) are taken from there."""
    S = len(solids)
    same = np.array([before is not None and p is before["solids"][i] for i, p in enumerate(solids)], dtype=bool)
    man = [before["man"][i] if same[i] else to_manifold(p) for i, p in enumerate(solids)]
    overlaps = overlap_volumes(man, OVERLAP_TOLERANCE * scene.diag**3, scene.groups.segment,
                               only=None if before is None else ~same)
    if before is not None:  # pairs of unchanged pieces overlap as before
        overlaps = sorted(overlaps + [o for o in before["overlaps"] if same[o["pieces"]].all()],
                          key=lambda o: tuple(o["pieces"]))
    table = None
    if options.kind == "mold":
        rem, table = _removal(solids, D, scene, [o["pieces"] for o in overlaps],
                              None if before is None else before["table"], same)
    else:
        rem = [{"piece": i, "removable": None, "order": None, "blocked_by_cast": None, "blocked_by": []}
               for i in range(S)]
    return {"solids": solids, "man": man, "overlaps": overlaps, "rem": rem, "table": table}


def _carved(best: dict, directions, options: AssemblyOptions, scene: _Scene) -> tuple[dict, list[dict]]:
    """Pieces carved along a removal order (:func:`mold.sequence.carve_sequence`),
    checked again; kept when they rank no worse (overlaps, then blocked pieces).
    A carve must keep a mold that enclosed its cast enclosing it."""
    S = len(directions)
    walls = best["walls"]
    diag, groups, casts = scene.diag, scene.groups, scene.casts
    far = 2.0 * diag + options.wall
    paths = [sweep_solid(walls.patch_V[s], walls.patch_faces[s], directions[s], far, "plane") for s in range(S)]
    patches = [Solid(walls.patch_V[s], walls.patch_faces[s]) for s in range(S)]
    blocked = np.zeros((S, S), dtype=bool)
    for r in best["rem"]:
        blocked[r["piece"], r["blocked_by"]] = True
    by_cast = np.array([bool(r["blocked_by_cast"]) for r in best["rem"]])
    accept: Callable[[list[Solid]], bool] | None = None
    if scene.cast_closed:

        def encloses(trial: list[Solid]) -> bool:
            return seals(cavity_by_mold([to_manifold(p) for p in trial], casts, groups))

        accept = encloses if _sealed(best, scene) else None  # a leaking mold cannot get worse
    seq = carve_sequence(best["solids"], paths, patches, blocked, by_cast, diag, accept)
    if not seq.carved:
        return best, []
    trial = {**best, **_checked(seq.solids, directions, options, scene, best)}

    if _rank(trial) > _rank(best):
        return best, []
    return trial, seq.carved


def _rank(b: dict) -> tuple[int, int]:
    """Overlapping pairs, then pieces that cannot leave (fewer is better)."""
    return len(b["overlaps"]), -sum(r["removable"] for r in b["rem"])


def _sealed(b: dict, scene: _Scene) -> bool:
    """Whether the pieces of ``b`` (a :func:`_checked` result) enclose every mold's cast."""
    return seals(cavity_by_mold(b["man"], scene.casts, scene.groups))


def _shell_backs(best: dict, directions, options: AssemblyOptions, scene: _Scene) -> tuple[dict, list[int]]:
    """Pieces whose planar back reaches into the cast or into another piece,
    tried one at a time with a shell back (the patch swept ``wall`` along d,
    :func:`mold.pieces.sweep_solid`), which stays next to its own patch;
    each kept where the pieces then rank better (:func:`_rank`) and a mold
    that sealed its cavity still does. Returns the pieces and those changed."""
    walls, S = best["walls"], len(directions)
    if options.back != "mixed" or walls is None:
        return best, []
    tol = OVERLAP_TOLERANCE * scene.diag**3
    inside = cast_overlaps(best["man"], scene.casts, scene.groups) if scene.cast_closed else [0.0] * S
    touched = {s for o in best["overlaps"] for s in o["pieces"]} | {s for s in range(S) if inside[s] > tol}
    sealed = scene.cast_closed and _sealed(best, scene)
    changed = []
    for s in sorted(touched, key=lambda s: -inside[s]):  # the deepest into the cast first
        solids = list(best["solids"])
        solids[s] = sweep_solid(walls.patch_V[s], walls.patch_faces[s], directions[s], options.wall, "shell")
        trial = {**best, **_checked(solids, directions, options, scene, best)}
        if _rank(trial) < _rank(best) and (not sealed or _sealed(trial, scene)):
            best = trial
            changed.append(s)
    return best, changed


def build_assembly(V: np.ndarray, F: np.ndarray, segment_of_face: np.ndarray, directions: np.ndarray,
                   options: AssemblyOptions, cast_closed: bool, progress: Progress | None = None) -> Assembly:
    """Build and check the pieces of a deformed, segmented surface.

    Parameters
    ----------
    V : (n, 3) float64
        Deformed surface vertices, input units.
    F : (m, 3) int64
        Its faces.
    segment_of_face : (m,) int64
        Segment of each face, in [0, S).
    directions : (S, 3) float64
        Unit direction of each segment.
    options : AssemblyOptions
    cast_closed : bool
        The cast is a closed surface: its overlap with the pieces and the
        cavity are checked.
    progress : callable, optional
        ``progress("mold", fraction, message)``.

    Returns
    -------
    Assembly
    """
    S = len(directions)
    if progress is not None:
        progress("mold", 0.0, "building the pieces")
    diag = float(np.linalg.norm(V.max(0) - V.min(0)))
    groups = mold_groups(V, F, segment_of_face, S)
    casts = mold_casts(V, F, groups)
    cast_closed = cast_closed and not open_casts(casts)
    scene = _Scene(diag, Solid(V, F), cast_closed, groups, casts,
                   cast_faces(V, F, cast_closed, groups.face) if options.kind == "mold" else {}, options.workers)
    tried: list[dict] = []
    if options.kind == "mold":
        widths = ([options.contact_width] if options.contact_width is not None
                  else [CONTACT_FRACTION * options.wall * 0.5**k for k in range(CONTACT_HALVINGS)])
        best: dict | None = None
        best_rank: tuple[int, int] = (0, 0)
        plan = wall_plan(V, F, segment_of_face, directions)
        plan = replace(plan, cap=np.minimum(plan.cap, rim_clearance(plan, V, F, directions, widths)))
        for k, w in enumerate(widths):
            b = _pieces(V, F, segment_of_face, directions, options, w, scene, plan)
            n_rem = sum(r["removable"] for r in b["rem"])
            tried.append({"width": w, "overlaps": len(b["overlaps"]), "removable": n_rem})
            rank = (len(b["overlaps"]), -n_rem)  # ties keep the wider walls
            if best is None or rank < best_rank:
                best, best_rank = b, rank
            if progress is not None:
                progress("mold", 0.5 * (k + 1) / len(widths), f"contact walls {w:.3g}")
            if not b["overlaps"] and n_rem == S:
                break
    else:
        best = _pieces(V, F, segment_of_face, directions, options, None, scene)
    assert best is not None
    carved: list[dict] = []
    shell_backs: list[int] = []
    if options.kind == "mold" and (best["overlaps"] or not all(r["removable"] for r in best["rem"])):
        best, shell_backs = _shell_backs(best, directions, options, scene)
    if options.kind == "mold" and (best["overlaps"] or not all(r["removable"] for r in best["rem"])):
        if progress is not None:
            progress("mold", 0.5, "carving the pieces along a removal order")
        best, carved = _carved(best, directions, options, scene)
    man = best["man"]
    return Assembly(
        options=options,
        solids=best["solids"],
        overlaps=best["overlaps"],
        removal=best["rem"],
        walls=best["walls"],
        width=best["width"],
        tried=tried,
        checks=[solid_checks(p) for p in best["solids"]],
        manifold_status=[mi.status().name for mi in man],
        cast_overlap=cast_overlaps(man, casts, groups) if cast_closed else [],
        cavity=cavity_by_mold(man, casts, groups) if (cast_closed and options.kind == "mold") else None,
        overlap_tolerance=OVERLAP_TOLERANCE * diag**3,
        carved=carved,
        groups=groups,
        shell_backs=shell_backs,
    )
