"""Mold pieces and milled parts as watertight solids (Herholz et al. 2015, Sec. 8.1, 8.2).

Mold piece of segment C with direction d: the region swept by C along +d up
to a planar back orthogonal to d, at ``wall`` beyond C's highest point. Its
boundary is C (reversed: the piece's outside there is the cast), the seam
edges extruded along d (side walls), and C projected onto the back plane.
Because C is a height field for d (C1 + C2 after deformation), the projected
back triangles do not overlap and the solid is watertight by construction.

Milled part (Sec. 8.2): the region swept by C along -d down to a flat base.

Removability (Sec. 3.4, 9.1; not in the paper): piece k is pulled along d_k.
It is blocked by the cast or by piece j when a ray along +d_k from a point
of piece k hits that obstacle, or a ray along -d_k from a point of the
obstacle hits piece k (vertex-face contacts in both directions). A removal
order repeatedly takes a piece whose blockers have all been removed.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass

import numpy as np

from segment.geometry import face_normals_areas

UNIT_TO_M = {"mm": 1e-3, "cm": 1e-2, "m": 1.0, "in": 0.0254}


@dataclass(frozen=True)
class Solid:
    """A closed triangle mesh: V (n, 3) float64, F (m, 3) int64, outward."""

    V: np.ndarray
    F: np.ndarray


def signed_volume(V: np.ndarray, F: np.ndarray) -> float:
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def sweep_solid(V: np.ndarray, F: np.ndarray, u: np.ndarray, offset: float) -> Solid:
    """Solid swept by the surface patch (V, F) along u to a plane orthogonal to u.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
        A height-field patch for u or -u (no overlaps in projection).
    u : (3,) float64
        Unit sweep direction.
    offset : float
        Distance of the plane beyond the patch's extreme point along u.

    Returns
    -------
    Solid
        Outward oriented (flipped if the construction came out inside-out).
    """
    used = np.unique(F)
    remap = np.full(len(V), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    P = V[used]
    Fl = remap[F]
    h = P @ u
    top = h.max() + offset
    Q = P + (top - h)[:, None] * u  # projection onto the back plane
    n = len(P)
    # boundary half-edges of the patch
    he = np.concatenate([Fl[:, [0, 1]], Fl[:, [1, 2]], Fl[:, [2, 0]]])
    key = he[:, 0] * n + he[:, 1]
    rev = he[:, 1] * n + he[:, 0]
    bnd = he[~np.isin(key, rev)]
    a, b = bnd[:, 0], bnd[:, 1]
    walls = np.concatenate([np.stack([a, b, b + n], 1), np.stack([a, b + n, a + n], 1)])
    Fs = np.concatenate([Fl[:, ::-1], Fl + n, walls])
    Vs = np.concatenate([P, Q])
    if signed_volume(Vs, Fs) < 0:
        Fs = Fs[:, ::-1]
    return Solid(Vs, Fs)


def _manifold(s: Solid):
    import manifold3d as m3d

    mesh = m3d.Mesh(vert_properties=np.ascontiguousarray(s.V, dtype=np.float32), tri_verts=np.ascontiguousarray(s.F, dtype=np.uint32))
    return m3d.Manifold(mesh)


def solid_checks(s: Solid) -> dict:
    """Watertightness (every edge has two faces, consistently) and volume."""
    he = np.concatenate([s.F[:, [0, 1]], s.F[:, [1, 2]], s.F[:, [2, 0]]])
    n = len(s.V)
    key = he[:, 0] * n + he[:, 1]
    rev = he[:, 1] * n + he[:, 0]
    uniq, cnt = np.unique(key, return_counts=True)
    watertight = bool(np.all(cnt == 1) and np.all(np.isin(rev, key)))
    return {"watertight": watertight, "volume": signed_volume(s.V, s.F)}


def removal_analysis(pieces: list[Solid], directions: np.ndarray, cast: Solid | None, eps: float, max_points: int = 4000, rng=None) -> list[dict]:
    """Blockers of every piece and a removal order.

    Returns
    -------
    list of dict
        Per piece: ``blocked_by_cast``, ``blocked_by`` (piece ids),
        ``removable`` (within the order found), ``order`` (position or None).
    """
    rng = np.random.default_rng(0) if rng is None else rng

    def pts(s: Solid) -> np.ndarray:
        # face centroids moved 10 eps inside the solid: a point on a shared
        # contact wall must be tested from within its own piece
        N, _ = face_normals_areas(s.V, s.F)
        P = s.V[s.F].mean(1) - 10 * eps * N
        if len(P) > max_points:
            P = P[rng.choice(len(P), max_points, replace=False)]
        return P

    from segment.ambient import RayCaster

    samples = [pts(p) for p in pieces]
    casters = [RayCaster(p.V, p.F) for p in pieces]  # one BVH per solid, reused by every query
    cast_samples = pts(cast) if cast is not None else None
    cast_caster = RayCaster(cast.V, cast.F) if cast is not None else None

    def hits(caster, origins, d) -> bool:
        if len(origins) == 0:
            return False
        D = np.broadcast_to(d / np.linalg.norm(d), origins.shape)
        return bool(caster.any_hit(origins, D, tmin=eps, enter_only=True).any())

    k = len(pieces)
    blocked = [set() for _ in range(k)]
    by_cast = [False] * k
    for i in range(k):
        d = np.asarray(directions[i], dtype=np.float64)
        for j in range(k):
            if i != j and (hits(casters[j], samples[i], d) or hits(casters[i], samples[j], -d)):
                blocked[i].add(j)
        if cast is not None:
            by_cast[i] = hits(cast_caster, samples[i], d) or hits(casters[i], cast_samples, -d)
    order: list[int] = []
    removed: set[int] = set()
    progress = True
    while progress:
        progress = False
        for i in range(k):
            if i in removed or by_cast[i]:
                continue
            if blocked[i] <= removed:
                order.append(i)
                removed.add(i)
                progress = True
    return [
        {
            "piece": i,
            "removable": i in removed,
            "order": order.index(i) if i in removed else None,
            "blocked_by_cast": by_cast[i],
            "blocked_by": sorted(blocked[i]),
        }
        for i in range(k)
    ]


def machine_transform(tool_axis: np.ndarray, V: np.ndarray, x_axis: np.ndarray | None = None) -> np.ndarray:
    """4x4 transform that takes ``tool_axis`` to +Z and the stock's min corner to 0.

    ``x_axis`` (orthogonal to the tool axis, e.g. a build frame's first
    principal direction) fixes the machine X; default any orthogonal axis.
    """
    z = tool_axis / np.linalg.norm(tool_axis)
    if x_axis is not None and np.linalg.norm(np.cross(x_axis, z)) > 1e-6:
        x = x_axis - (x_axis @ z) * z
    else:
        a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(a, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # rows: new axes
    W = V @ R.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -W.min(0)
    return T


def build_and_export(result, params, out_dir: str, Vc: np.ndarray, Fc: np.ndarray, progress=None) -> dict:
    """Build mold pieces (mode "mold") or milled parts (mode "mill") from the
    deformed mesh in input units, validate them and write every export."""
    import trimesh

    dfm, seg, mesh = result.deformation, result.segmentation, result.mesh
    # map deformation faces (with original vertex ids) to the compacted mesh
    used = np.unique(dfm.F)
    remap = np.full(len(dfm.V), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    Fseg = remap[dfm.F]
    S = seg.n_segments
    D = seg.seg_direction
    diag = float(np.linalg.norm(Vc.max(0) - Vc.min(0)))
    wall = params.wall_thickness if params.wall_thickness is not None else 0.1 * diag
    mode = params.mode
    solids: list[Solid] = []
    for s in range(S):
        Fs = Fseg[dfm.segment_of_face == s]
        u = D[s] if mode == "mold" else -D[s]
        solids.append(sweep_solid(Vc, Fs, u, wall if mode == "mold" else 0.05 * diag))
        if progress is not None:
            progress("mold", 0.3 * (s + 1) / S, f"piece {s + 1}/{S}")
    checks = [solid_checks(p) for p in solids]
    # overlaps between pieces (and with the cast) by robust booleans
    man = [_manifold(p) for p in solids]
    cast_closed = bool(mesh.watertight)
    cast_m = _manifold(Solid(Vc, Fc)) if cast_closed else None
    overlaps = []
    for i in range(S):
        for j in range(i + 1, S):
            v = (man[i] ^ man[j]).volume()
            if v > 1e-9 * diag**3:
                overlaps.append({"pieces": [i, j], "volume": float(v)})
    cast_overlap = []
    if cast_m is not None:
        for i in range(S):
            v = (man[i] ^ cast_m).volume()
            cast_overlap.append(float(v))
    if progress is not None:
        progress("mold", 0.6, "removability")
    rem = removal_analysis(
        solids, D if mode == "mold" else -D, Solid(Vc, Fc) if mode == "mold" else None, eps=1e-4 * diag
    )
    # exports
    pieces_dir = os.path.join(out_dir, "pieces")
    mill_dir = os.path.join(out_dir, "mill")
    os.makedirs(pieces_dir, exist_ok=True)
    os.makedirs(mill_dir, exist_ok=True)
    manifest = []
    artifacts = []
    from app.pipeline import segment_colors, sha256_file

    colors = segment_colors(S)
    scene = trimesh.Scene()
    preview = trimesh.Scene()
    to_m = UNIT_TO_M[params.unit]
    yup = np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]], dtype=float)
    for s, p in enumerate(solids):
        tm = trimesh.Trimesh(p.V, p.F, process=False)
        name = f"piece_{s:02d}.stl"
        tm.export(os.path.join(pieces_dir, name))
        tool = -D[s] if mode == "mold" else D[s]
        fr = result.facesets.frames
        T = machine_transform(tool, p.V, None if fr is None else fr[seg.seg_label[s]][0])
        tm_m = tm.copy()
        tm_m.apply_transform(T)
        tm_m.export(os.path.join(mill_dir, name))
        lo, hi = tm_m.vertices.min(0), tm_m.vertices.max(0)
        manifest.append({
            "piece": s,
            "file": f"mill/{name}",
            "stock_size": (hi - lo).tolist(),
            "cut_depth": float(hi[2] - lo[2]),
            "direction_world": D[s].tolist(),
            "tool_axis_world": tool.tolist(),
            "transform": T.tolist(),
            "unit": params.unit,
        })
        scene.add_geometry(tm, node_name=f"piece_{s:02d}", geom_name=f"piece_{s:02d}")
        pv = tm.copy()
        pv.apply_scale(to_m)
        pv.apply_transform(yup)
        pv.visual.face_colors = np.r_[colors[s], 255]
        preview.add_geometry(pv, node_name=f"piece_{s:02d}", geom_name=f"piece_{s:02d}")
    cast = trimesh.Trimesh(Vc, Fc, process=False)
    scene.add_geometry(cast, node_name="cast", geom_name="cast")
    with open(os.path.join(mill_dir, "manifest.json"), "w") as fh:
        json.dump({"unit": params.unit, "pieces": manifest}, fh, indent=1)
    scene.export(os.path.join(out_dir, "assembly.3mf"))
    preview.export(os.path.join(out_dir, "preview.glb"))
    for root in ("pieces", "mill"):
        for fname in sorted(os.listdir(os.path.join(out_dir, root))):
            path = os.path.join(out_dir, root, fname)
            artifacts.append({"name": f"{root}/{fname}", "size": os.path.getsize(path), "sha256": sha256_file(path)})
    for fname in ("assembly.3mf", "preview.glb"):
        path = os.path.join(out_dir, fname)
        artifacts.append({"name": fname, "size": os.path.getsize(path), "sha256": sha256_file(path)})
    if progress is not None:
        progress("mold", 1.0, "exported")
    per = []
    for s in range(S):
        per.append({
            "piece": s,
            "watertight": checks[s]["watertight"],
            "volume": checks[s]["volume"],
            "manifold_status": str(man[s].status()),
            "cast_overlap_volume": cast_overlap[s] if cast_overlap else None,
            **{k: v for k, v in rem[s].items() if k != "piece"},
        })
    valid = sum(1 for p in per if p["watertight"] and p["volume"] > 0)
    return {
        "mode": mode,
        "wall_thickness": wall,
        "unit": params.unit,
        "pieces": per,
        "valid_pieces": valid,
        "piece_overlaps": overlaps,
        "removal_order": [r["piece"] for r in sorted((r for r in rem if r["removable"]), key=lambda r: r["order"])],
        "all_removable": all(r["removable"] for r in rem),
        "overlap_tolerance_volume": 1e-9 * diag**3,
        "artifacts": artifacts,
    }
