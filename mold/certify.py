"""A verdict on a result computed from its outputs alone (Sec. 3, 3.1, 6, 8.1).

Nothing the optimizer or the piece builder reported is trusted: every check
reads the input surface, the deformed (cast) surface with its segment labels
and directions, and the piece solids.

- C1: d . n >= 0 on every face of every segment of the deformed surface.
- C2: no two faces of a segment overlap in projection along d (the exact 2D
  test of the occlusion marks, :func:`segment.occlusion.overlapped_faces`).
- Shell (mold): at every seam edge of the deformed surface some contact
  wall lets both pieces slide off (the paper's Eq. 4, d_b . t_i >= 0 and
  d_a . t_j >= 0, for a wall along the normal; any wall between the two
  directions for ours, :func:`check_shell`). The exact piece checks below
  are the ground truth; this one names the seam edges at fault.
- Deviation: the two-sided Hausdorff distance between input and cast,
  from dense samples plus vertices of each surface to the other by exact
  point-triangle distances (an upper bound within the sample spacing of
  the distance from each sample: :class:`deform.deviation.SurfaceDistance`).
- Pieces: watertight and of positive volume; pairwise overlap volume by
  manifold3d booleans; mold with a closed cast: no piece inside the cast and
  the enclosed cavity equal to the cast's volume; every piece leaves by a
  translation along its direction in some order (:mod:`mold.removal`, an
  exact test: it cannot miss a thin blocker). Separate bodies get separate
  molds (:mod:`mold.molds`): overlaps, the cast, the cavity and removal are
  checked within each mold.

Lengths are in input units; tolerances are relative to the input's bounding
box diagonal (:data:`CHECK_TOL`).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from deform.deviation import SurfaceDistance, farthest_sample
from mold.channels import MAX_TILT_DEG, CutChannels, channel_solid
from mold.keys import Key, key_solids
from mold.molds import MoldGroups, cast_overlaps, cavity_by_mold, mold_casts, mold_groups, one_mold, open_casts
from mold.pieces import (
    Solid,
    body_count,
    overlap_volumes,
    seals,
    solid_checks,
    to_manifold,
)
from mold.removal import removal_table
from segment.energy import wall_shell_fails
from segment.geometry import face_graph, face_normals_areas, winding_edge_vectors
from segment.occlusion import overlapped_faces

#: Locations listed per check at most (every violation is counted).
MAX_WHERE = 20
#: Seam edges violating Eq. 4 listed at most: each one is named.
MAX_SEAM_EDGES = 1000


@dataclass(frozen=True)
class CheckTolerances:
    """Tolerances of the checks, relative to the input's bbox diagonal D.

    Attributes
    ----------
    front_dot : float
        C1 and Eq. 4 hold when the dot product is >= -front_dot (unitless).
    overlap_volume : float
        Two solids overlap when they share more than overlap_volume * D^3.
    removal_area : float
        Removal: a projected overlap counts above removal_area * D^2.
    removal_height : float
        Removal: B is ahead of A by more than removal_height * D, or on it
        within that.
    removal_dot : float
        Removal: a face leads the motion when n . d > removal_dot (unitless;
        the contact walls are built to the same tolerance, Eq. 4).
    deviation_rounding : float
        Deviation of a moved surface: a face whose corners moved by delta is
        measured when delta + deviation_rounding * D exceeds the largest
        distance found (the distance to a face is computed to rounding).
    """

    front_dot: float = 1e-9
    overlap_volume: float = 1e-9
    removal_area: float = 1e-12
    removal_height: float = 1e-9
    removal_dot: float = 1e-6
    deviation_rounding: float = 1e-12


CHECK_TOL = CheckTolerances()


@dataclass(frozen=True)
class Reason:
    """One failed check.

    Attributes
    ----------
    check : str
        c1, c2, shell, deviation, watertight, volume, overlap, cast, cast_overlap,
        cavity, removal, sprue, vent or channels.
    detail : str
        A sentence with the numbers.
    where : dict
        Location: segment or piece ids and points (input units).
    """

    check: str
    detail: str
    where: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"check": self.check, "detail": self.detail, "where": self.where}


@dataclass
class Verdict:
    """Whether a caster (or machinist) could use the result, and why not.

    Attributes
    ----------
    manufacturable : bool
        No check failed.
    reasons : list of Reason
        Every failed check.
    measured : dict
        The numbers behind every check, failed or not.
    """

    manufacturable: bool
    reasons: list[Reason]
    measured: dict

    def to_dict(self) -> dict:
        return {"manufacturable": self.manufacturable, "reasons": [r.to_dict() for r in self.reasons],
                "measured": self.measured}


def _points(P: np.ndarray) -> list[list[float]]:
    return [[float(x) for x in p] for p in P[:MAX_WHERE]]


def check_height_fields(V: np.ndarray, F: np.ndarray, segment_of_face: np.ndarray, directions: np.ndarray,
                        tol: CheckTolerances = CHECK_TOL) -> tuple[list[Reason], dict]:
    """C1 and C2 on every segment of the deformed surface.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    segment_of_face : (m,) int64
    directions : (S, 3) float64
    """
    N, _ = face_normals_areas(V, F)
    C = V[F].mean(1)
    reasons, per = [], []
    for s, d in enumerate(directions):
        idx = np.flatnonzero(segment_of_face == s)
        back = idx[N[idx] @ d < -tol.front_dot]
        over = idx[overlapped_faces(V, F[idx], d)] if len(idx) else idx
        per.append({"segment": s, "back_facing": int(len(back)), "overlapping": int(len(over))})
        if len(back):
            reasons.append(Reason("c1", f"segment {s}: {len(back)} faces face away from its direction "
                                  f"(d.n down to {float((N[back] @ d).min()):.3g})",
                                  {"segment": s, "faces": back[:MAX_WHERE].tolist(), "points": _points(C[back])}))
        if len(over):
            reasons.append(Reason("c2", f"segment {s}: {len(over)} faces overlap another of its faces "
                                  "in projection along its direction",
                                  {"segment": s, "faces": over[:MAX_WHERE].tolist(), "points": _points(C[over])}))
    return reasons, {"segments": per}


def seam_tangents(V: np.ndarray, F: np.ndarray) -> tuple:
    """Dual edges with the outward tangents of both faces at their shared edge (Eq. 2).

    Returns
    -------
    i, j : (k,) int64
        The two faces of each interior edge.
    ti, tj : (k, 3) float64
        Unit tangents in each face's plane, orthogonal to the edge, pointing
        out of the face.
    mid : (k, 3) float64
        Edge midpoints.
    E : (k, 2) int64
        Edge vertices.
    """
    g = face_graph(F)
    E = g.edges[g.dual_edge]
    p, q = V[E[:, 0]], V[E[:, 1]]
    e = q - p
    e /= np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-300)

    def tangent(f):
        r = V[F[f]].sum(1) - p - q  # the third corner: the corners' sum minus the edge's ends
        t = p - r
        t -= np.einsum("ij,ij->i", t, e)[:, None] * e
        return t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-300)

    return g.dual_i, g.dual_j, tangent(g.dual_i), tangent(g.dual_j), 0.5 * (p + q), E


def check_build_volume(sizes: np.ndarray, box: tuple[float, float, float], tol: float) -> tuple[list[Reason], dict]:
    """Every piece's stock within the build box.

    Parameters
    ----------
    sizes : (P, 3) float64
        Each piece's extent in its machine frame: across the tool (x, y) and
        along it (z), input units (as ``mill/manifest.json``'s ``stock_size``).
    box : (dx, dy, dz)
        The build volume: dz along the tool, dx and dy across it in either order.
    tol : float
        Slack, input units.
    """
    bx = sorted(box[:2])
    over = []
    for p, (x, y, z) in enumerate(np.asarray(sizes, dtype=np.float64)):
        a, b = sorted((x, y))
        if a > bx[0] + tol or b > bx[1] + tol or z > box[2] + tol:
            over.append(p)
    measured = {"box": list(box), "pieces_over": over}
    reasons = [Reason("build_volume", f"piece {p} is {sizes[p][0]:.4g} x {sizes[p][1]:.4g} x {sizes[p][2]:.4g}, "
                      f"more than the build volume {box[0]:g} x {box[1]:g} x {box[2]:g}", {"piece": p})
               for p in over]
    return reasons, measured


def check_shell(V: np.ndarray, F: np.ndarray, segment_of_face: np.ndarray, directions: np.ndarray,
                tol: CheckTolerances = CHECK_TOL) -> tuple[list[Reason], dict]:
    """The shell constraint at every seam edge of the deformed surface.

    A seam edge passes when the two pieces' sweeps along their directions,
    seen in the plane across the edge, lie on their own sides of a common
    contact wall (:func:`segment.energy.wall_shell_fails`): then neither
    enters nor blocks the other there. The paper's Eq. 4 is the case of a
    wall along the surface normal; edges where only a tilted wall works are
    counted as ``eq4_normal_wall_edges`` (information, not a violation).
    """
    i, j, ti, tj, mid, E = seam_tangents(V, F)
    a, b = segment_of_face[i], segment_of_face[j]
    seam = a != b
    i, j, ti, tj, mid, a, b, E = i[seam], j[seam], ti[seam], tj[seam], mid[seam], a[seam], b[seam], E[seam]
    D = directions
    ev = winding_edge_vectors(V, F, i, E)
    bad = wall_shell_fails(D[a], D[b], ti, tj, ev, tol.front_dot)
    eq4 = (np.einsum("ij,ij->i", D[b], ti) < -tol.front_dot) | (np.einsum("ij,ij->i", D[a], tj) < -tol.front_dot)
    measured = {"seam_edges": int(seam.sum()), "violating_edges": int(bad.sum()),
                "eq4_normal_wall_edges": int(eq4.sum()), "test": "contact wall"}
    if not bad.any():
        return [], measured
    pairs = sorted({(int(x), int(y)) for x, y in zip(np.minimum(a, b)[bad], np.maximum(a, b)[bad], strict=True)})
    edges = [{"faces": [int(x), int(y)], "segments": [int(sa), int(sb)], "midpoint": [float(c) for c in p]}
             for x, y, sa, sb, p in zip(i[bad], j[bad], a[bad], b[bad], mid[bad], strict=True)][:MAX_SEAM_EDGES]
    return [Reason("shell", f"{int(bad.sum())} of {int(seam.sum())} seam edges violate the shell constraint: "
                   "no contact wall lets the pieces on their sides slide apart there",
                   {"segment_pairs": [list(p) for p in pairs], "edges": edges})], measured


@dataclass(frozen=True)
class Deviation:
    """Two-sided Hausdorff distance between input and cast (input units).

    Attributes
    ----------
    distance : float
    fraction : float
        Over the input's bbox diagonal.
    point : (3,) float64
        Where the maximum is, on the surface it was measured from.
    on : {"input", "cast"}
        Which surface ``point`` lies on.
    input_to_cast, cast_to_input : float
        The two one-sided maxima.
    """

    distance: float
    fraction: float
    point: np.ndarray
    on: Literal["input", "cast"]
    input_to_cast: float
    cast_to_input: float


def deviation(V0: np.ndarray, F0: np.ndarray, V1: np.ndarray, F1: np.ndarray, levels: int = 2,
              moved: bool = False) -> Deviation:
    """Two-sided Hausdorff distance from dense samples (vertices included) of each surface to the other.

    ``moved``: V1 (n1 >= n, 3) holds V0's vertices where a deformation moved
    them (vertex i of V1 is vertex i of V0), and faces of F0 and F1 with the
    same three vertices are the same triangle moved. Faces whose corners
    moved less than the largest distance found (less
    ``CHECK_TOL.deviation_rounding``) are then not measured
    (:func:`deform.deviation.farthest_sample`); the result is the same.
    """
    diag = float(np.linalg.norm(V0.max(0) - V0.min(0)))
    b0, b1 = _moved_bounds(V0, F0, V1, F1) if moved else (np.full(len(F0), np.inf), np.full(len(F1), np.inf))
    b0, b1 = b0 + CHECK_TOL.deviation_rounding * diag, b1 + CHECK_TOL.deviation_rounding * diag
    with ThreadPoolExecutor(2) as ex:  # the sample trees build without the GIL
        build1 = ex.submit(SurfaceDistance, V1, F1, levels)
        to0, to1 = SurfaceDistance(V0, F0, levels), build1.result()
    d01, p01 = farthest_sample(V0, F0, to1, b0, levels)
    d10, p10 = farthest_sample(V1, F1, to0, b1, levels)
    on: Literal["input", "cast"] = "input" if d01 >= d10 else "cast"
    dist, point = (d01, p01) if on == "input" else (d10, p10)
    return Deviation(dist, dist / diag if diag > 0 else 0.0, point, on, d01, d10)


#: Surfaces of fewer vertices name a triangle by one int64 key (n**3 < 2**63).
_KEY_VERTICES = 2**21


def _moved_bounds(V0: np.ndarray, F0: np.ndarray, V1: np.ndarray, F1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per face of F0 and of F1: the largest move of its corners when the other
    surface holds the same triangle, else inf; (m0,) and (m1,) float64."""
    S = np.sort(np.concatenate([F0, F1]), axis=1)
    n = len(V1)
    if n < _KEY_VERTICES:  # a triangle's sorted corners as one int64 key (an axis-0 unique sorts rows)
        ids = (S[:, 0] * n + S[:, 1]) * n + S[:, 2]
    else:
        _, ids = np.unique(S, axis=0, return_inverse=True)
    i0, i1 = ids[: len(F0)], ids[len(F0):]
    move = np.full(len(V1), np.inf)
    move[: len(V0)] = np.linalg.norm(V1[: len(V0)] - V0, axis=1)
    b0 = np.where(np.isin(i0, i1), move[F0].max(1, initial=0.0), np.inf)
    b1 = np.where(np.isin(i1, i0), move[F1].max(1, initial=0.0), np.inf)
    return b0, b1


def check_deviation(dev: Deviation, max_deviation: float) -> tuple[list[Reason], dict]:
    """The cast within ``max_deviation`` (input units) of the input, both ways."""
    measured = {"max_deviation": dev.distance, "max_deviation_fraction": dev.fraction,
                "input_to_cast": dev.input_to_cast, "cast_to_input": dev.cast_to_input,
                "tolerance": float(max_deviation), "where": {"point": dev.point.tolist(), "on": dev.on}}
    if dev.distance <= max_deviation:
        return [], measured
    return [Reason("deviation", f"the cast deviates from the input by {dev.distance:.4g} "
                   f"({dev.fraction:.2%} of the diagonal), more than the tolerance {max_deviation:.4g}",
                   {"point": dev.point.tolist(), "on": dev.on})], measured


def check_pieces(solids: list[Solid], directions: np.ndarray, cast: Solid, cast_closed: bool,
                 kind: Literal["mold", "mill"], diag: float,
                 tol: CheckTolerances = CHECK_TOL,
                 segment_of_face: np.ndarray | None = None,
                 plugs: list[tuple[int, Solid]] | None = None) -> tuple[list[Reason], dict]:
    """Watertight, positive volume, no overlaps; for molds also cast overlap,
    cavity and removal (see the module docstring), each within its mold
    (:mod:`mold.molds`; ``segment_of_face`` (m,) int64 tells each piece's
    faces, None: all pieces in one mold). ``plugs`` fill the channels cut
    into a mold's pieces for its cavity check: (mold, solid) pairs."""
    reasons: list[Reason] = []
    k = len(solids)
    checks = [solid_checks(p) for p in solids]
    for s, c in enumerate(checks):
        if not c["watertight"]:
            reasons.append(Reason("watertight", f"piece {s} is not a closed surface", {"piece": s}))
        if not c["volume"] > 0:
            reasons.append(Reason("volume", f"piece {s} has volume {c['volume']:.3g} (inside out or empty)",
                                  {"piece": s}))
    man = [to_manifold(p) for p in solids]
    vtol = tol.overlap_volume * diag**3
    groups = (one_mold(len(cast.F), k, body_count(cast.F)) if segment_of_face is None
              else mold_groups(cast.V, cast.F, segment_of_face, k))
    overlaps = overlap_volumes(man, vtol, groups.segment)
    pairs = [o["pieces"] for o in overlaps]
    reasons += [Reason("overlap", f"pieces {a} and {b} overlap by a volume of {o['volume']:.4g}",
                       {"pieces": [a, b]}) for o in overlaps for a, b in [o["pieces"]]]
    measured: dict = {"pieces": k, "molds": groups.count, "watertight": [c["watertight"] for c in checks],
                      "volumes": [float(c["volume"]) for c in checks], "overlaps": overlaps}
    if kind != "mold":
        return reasons, measured
    casts = mold_casts(cast.V, cast.F, groups) if cast_closed else []
    broken = open_casts(casts)
    for g in broken:
        of = f"mold {g}'s cast" if groups.count > 1 else "the cast"
        reasons.append(Reason("cast", f"{of} (the deformed surface) is not a closed manifold although the input "
                              "is: overlaps with it and the cavity cannot be checked", {"mold": g}))
    cast_closed = cast_closed and not broken  # removal then counts both sides of its faces
    if cast_closed:
        inside = cast_overlaps(man, casts, groups)
        measured["cast_overlap_volumes"] = inside
        for s, v in enumerate(inside):
            if v > vtol:
                reasons.append(Reason("cast_overlap", f"piece {s} reaches into the cast by a volume of {v:.4g}",
                                      {"piece": s}))
        # with channels, float64 pieces: the cut walls and their plugs meet to rounding,
        # and in float32 a sliver between them leaks
        cav = cavity_by_mold([to_manifold(p, precise=True) for p in solids] if plugs else man, casts, groups, plugs)
        measured["cavity"] = cav
        for g, c in enumerate(cav["molds"] or [cav]):
            if not seals(c):
                of = f"mold {g}'s pieces" if groups.count > 1 else "the pieces"
                reasons.append(Reason("cavity", f"{of} enclose a cavity of {c['cavity_volume']:.6g}, its cast "
                                      f"has {c['cast_volume']:.6g}: the mold does not cast the input",
                                      {"mold": g, "pieces": groups.pieces_of(g).tolist()} if groups.count > 1 else {}))
    reasons += _removal(solids, directions, cast, cast_closed, diag, tol, measured,
                        pairs, groups)
    return reasons, measured


def _removal(solids, directions, cast: Solid, cast_closed: bool, diag: float, tol: CheckTolerances,
             measured: dict, overlapping: list[list[int]], groups: MoldGroups) -> list[Reason]:
    """Exact pairwise blocking, then a removal order; a reason per piece that cannot leave.

    Pieces that already overlap each other count as blocking each other: they
    cannot be separated as the mold intends.
    """
    t = removal_table(solids, directions, cast.V, cast.F, cast_closed, diag, overlapping,
                      molds=(groups.segment, groups.face), dot_tol=tol.removal_dot, area_rel=tol.removal_area,
                      h_rel=tol.removal_height)
    k = len(solids)
    measured["removal"] = {
        "order": t.order,
        "blocked_by": {str(a): np.flatnonzero(t.blocked[a]).tolist() for a in range(k)},
        "blocked_by_cast": t.by_cast.tolist(),
        "test": "exact",
    }
    out = []
    for a in range(k):
        if a not in t.order:
            what = ["the cast"] if t.by_cast[a] else []
            what += [f"piece {b}" for b in np.flatnonzero(t.blocked[a])]
            out.append(Reason("removal", f"piece {a} cannot be pulled out along its direction: "
                              f"{', '.join(what) or 'pieces that cannot leave first'} in the way",
                              {"piece": a, "contacts": t.contacts.get(a, [])[:MAX_WHERE]}))
    return out


def check_channels(cut: CutChannels, diag: float) -> tuple[list[Reason], dict]:
    """Every channel runs clear from the cast out of its mold, every air trap has a
    vent, and no piece was cut in two.

    A channel is clear when a core of half its radius, from its start on the
    cast to a radius beyond where it leaves the mold, meets no piece (boolean
    intersection volumes, exact to manifold3d's precision): the cavity then
    reaches the outside through it.
    """
    import manifold3d as m3d

    reasons: list[Reason] = []
    pieces = [to_manifold(p, precise=True) for p in cut.solids]
    rows = []
    for k, c in enumerate(cut.channels):
        core = channel_solid(c.start, c.axis, c.length + c.radius, 0.5 * c.radius, depth=0.0)
        lo, hi = np.asarray(core.bounding_box()[:3]), np.asarray(core.bounding_box()[3:])
        hit = []
        for s, p in enumerate(pieces):
            box = np.asarray(p.bounding_box())
            if (box[:3] > hi).any() or (box[3:] < lo).any():
                continue
            if float(m3d.Manifold.batch_boolean([p, core], m3d.OpType.Intersect).volume()) > 1e-12 * diag**3:
                hit.append(s)
        rows.append({"channel": k, "kind": c.kind, "clear": not hit})
        if hit:
            names = ", ".join(f"piece {s}" for s in hit)
            reasons.append(Reason(c.kind, f"the {c.kind} from {_fmt(c.start)} is blocked by {names}",
                                  {"point": c.start.tolist(), "pieces": hit}))
    for b in cut.blocked:
        reasons.append(Reason("vent", f"air is trapped at {_fmt(np.asarray(b['point']))}: no way up out of the mold "
                              f"within {MAX_TILT_DEG:g} degrees of the pour direction misses the cast",
                              {"point": b["point"]}))
    for s in cut.split:
        reasons.append(Reason("channels", f"the channels cut piece {s} into several parts", {"piece": s}))
    return reasons, {"channels": rows, "blocked": len(cut.blocked), "split": list(cut.split)}


def check_keys(keys: list[Key], solids: list[Solid], diag: float) -> tuple[list[Reason], dict]:
    """Every pin is part of its piece and clear of the piece its socket is in
    (boolean volumes, exact to manifold3d's precision)."""
    reasons: list[Reason] = []
    tol = 1e-9 * diag**3
    rows = []
    man: dict[int, object] = {}
    for k, key in enumerate(keys):
        for s in (key.pin_piece, key.socket_piece):
            man.setdefault(s, to_manifold(solids[s], precise=True))
        pin, _ = key_solids(key)
        loose = float((pin - man[key.pin_piece]).volume())
        jammed = float((pin ^ man[key.socket_piece]).volume())
        rows.append({"key": k, "on_piece": loose <= tol, "clear": jammed <= tol})
        if loose > tol:
            reasons.append(Reason("keys", f"the pin of key {k} at {_fmt(key.start)} is not part of piece "
                                  f"{key.pin_piece}", {"point": key.start.tolist(), "pieces": [key.pin_piece]}))
        if jammed > tol:
            reasons.append(Reason("keys", f"the pin of key {k} at {_fmt(key.start)} runs into piece "
                                  f"{key.socket_piece} (overlap {jammed:.3g})",
                                  {"point": key.start.tolist(), "pieces": [key.pin_piece, key.socket_piece]}))
    return reasons, {"keys": rows}


def _fmt(p: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:.4g}" for x in p) + ")"


def certify(V0: np.ndarray, F0: np.ndarray, V: np.ndarray, F: np.ndarray, segment_of_face: np.ndarray,
            directions: np.ndarray, solids: list[Solid] | None, kind: Literal["mold", "mill"],
            max_deviation: float, cast_closed: bool, measured_deviation: Deviation | None = None,
            channels: CutChannels | None = None, cavity: np.ndarray | None = None,
            keys: list[Key] | None = None) -> Verdict:
    """Check a result from its outputs (see the module docstring).

    Parameters
    ----------
    V0 : (n0, 3) float64
        Input surface vertices, input units.
    F0 : (m0, 3) int64
    V : (n, 3) float64
        Deformed (cast) surface, input units.
    F : (m, 3) int64
    segment_of_face : (m,) int64
        Segment of each deformed face.
    directions : (S, 3) float64
        Unit direction of each segment (mold pieces are pulled along +d).
    solids : list of Solid or None
        One piece per segment; None when no pieces were built.
    kind : {"mold", "mill"}
        mold: Eq. 4, cast overlap, cavity and removal apply as well.
    max_deviation : float
        Largest admitted distance between input and cast, input units.
    cast_closed : bool
        The cast is a closed surface.
    measured_deviation : Deviation, optional
        :func:`deviation` of these two surfaces, when already measured.
    channels : CutChannels, optional
        The sprue and vents cut into ``solids`` (mold): each must run clear
        from the cavity out of the mold (:func:`mold.channels.check_channels`),
        and the cavity is checked with them plugged.
    cavity : (n, 3) float64, optional
        The cavity's vertices (faces F) when the pieces were built around a
        scaled cast (shrinkage): the piece checks use it, deviation uses V.
    keys : list of Key, optional
        Registration keys on ``solids`` (:func:`check_keys`).

    Returns
    -------
    Verdict
    """
    diag = float(np.linalg.norm(V0.max(0) - V0.min(0)))
    reasons, measured = [], {}
    r, measured["height_fields"] = check_height_fields(V, F, segment_of_face, directions)
    reasons += r
    if kind == "mold":
        r, measured["shell"] = check_shell(V, F, segment_of_face, directions)
        reasons += r
    dev = deviation(V0, F0, V, F) if measured_deviation is None else measured_deviation
    r, measured["deviation"] = check_deviation(dev, max_deviation)
    reasons += r
    if solids is not None:
        plugs = None if channels is None else [(c.mold, p) for c, p in zip(channels.channels, channels.plugs,
                                                                            strict=True)]
        r, measured["pieces"] = check_pieces(solids, directions, Solid(V if cavity is None else cavity, F),
                                             cast_closed, kind, diag,
                                             segment_of_face=segment_of_face, plugs=plugs)
        reasons += r
        if channels is not None:
            r, measured["channels"] = check_channels(channels, diag)
            reasons += r
        if keys:
            r, measured["keys"] = check_keys(keys, solids, diag)
            reasons += r
    return Verdict(not reasons, reasons, measured)
