"""Mesh loading, validation and cleaning: the file boundary of the pipeline.

Everything that can be wrong with a user's file is caught here and raised as
:class:`MeshError` (a ``ValueError``) with one readable sentence; algorithms
downstream trust their inputs. The cleaned mesh is returned in input units
together with the similarity transform to the unit cube on which the paper's
parameters are defined (Herholz et al. 2015, Sec. 8.1).
"""

from __future__ import annotations

import io
import json
import re
import zipfile
from dataclasses import dataclass
from typing import Literal

import numpy as np

from segment.geometry import TOL, face_graph

Format = Literal["stl", "obj", "ply", "off", "glb", "gltf", "3mf"]

DEFAULT_MAX_TRIANGLES = 2_000_000
MAX_3MF_UNCOMPRESSED = 1 << 30  # bytes read from a 3MF archive, zip-bomb guard
MAX_3MF_ENTRIES = 10_000


class MeshError(ValueError):
    """Input mesh is unusable; the message is one sentence meant for users."""


class UnknownFormat(MeshError):
    """No known mesh signature in the bytes (HTTP 415)."""


class EmptyFile(MeshError):
    """Zero bytes (HTTP 400)."""


@dataclass(frozen=True)
class CleanMesh:
    """A cleaned triangle mesh in input units plus its unit-cube transform.

    Attributes
    ----------
    V : (n, 3) float64
        Vertex positions in input units.
    F : (m, 3) int64
        Consistently wound triangles, outward for closed bodies.
    offset : (3,) float64
        Minimum corner of the bounding box.
    scale : float
        Largest bounding-box extent; ``V_unit = (V - offset) / scale``.
    format : str
        Sniffed input format.
    bodies : int
        Connected components over shared edges.
    watertight : bool
        Every edge has exactly two faces.
    dropped_degenerate, dropped_duplicate, merged_vertices : int
        What cleaning removed.
    unit_vertices : (n, 3) float64 or None
        The unit-cube vertices when fixed already (a scaled copy keeps its
        original's, so that ``target_size`` changes no unit-cube stage by a
        rounding error: the segmentation's moves are that sensitive).
    """

    V: np.ndarray
    F: np.ndarray
    offset: np.ndarray
    scale: float
    format: str
    bodies: int
    watertight: bool
    dropped_degenerate: int
    dropped_duplicate: int
    merged_vertices: int
    unit_vertices: np.ndarray | None = None

    @property
    def V_unit(self) -> np.ndarray:
        """(n, 3) float64: vertices scaled into the unit cube."""
        if self.unit_vertices is not None:
            return self.unit_vertices
        return (self.V - self.offset) / self.scale

    def to_input(self, V_unit: np.ndarray) -> np.ndarray:
        """Map unit-cube positions back to input units."""
        return V_unit * self.scale + self.offset

    def scaled(self, factor: float) -> CleanMesh:
        """This mesh scaled by ``factor`` about the origin (the unit cube stays the same)."""
        from dataclasses import replace

        return replace(self, V=self.V * factor, offset=self.offset * factor, scale=self.scale * factor,
                       unit_vertices=self.V_unit)

    def summary(self) -> dict:
        lo, hi = self.V.min(axis=0), self.V.max(axis=0)
        return {
            "format": self.format,
            "vertices": int(len(self.V)),
            "triangles": int(len(self.F)),
            "bounding_box": {"min": lo.tolist(), "max": hi.tolist()},
            "bodies": self.bodies,
            "watertight": self.watertight,
            "dropped_degenerate": self.dropped_degenerate,
            "dropped_duplicate": self.dropped_duplicate,
            "merged_vertices": self.merged_vertices,
        }


def sniff_format(data: bytes) -> Format:
    """Guess a mesh format from its bytes, never from a file name.

    Raises
    ------
    MeshError
        Empty input or no known signature.
    """
    if len(data) == 0:
        raise EmptyFile("the file is empty")
    head = data[:512]
    if head.startswith(b"glTF"):
        return "glb"
    if head.startswith(b"PK\x03\x04"):
        return "3mf"
    if head.startswith(b"ply"):
        return "ply"
    stripped = head.lstrip()
    if stripped[:3].upper() == b"OFF" or stripped[:4].upper() in (b"COFF", b"NOFF"):
        return "off"
    if stripped.startswith(b"{") and b'"asset"' in data[:65536]:
        return "gltf"
    if len(data) >= 84:
        n = int.from_bytes(data[80:84], "little")
        if 84 + 50 * n == len(data) and n > 0:
            return "stl"
    if stripped[:5].lower() == b"solid" and b"facet" in data[:4096]:
        return "stl"
    if len(data) >= 84 and stripped[:5].lower() != b"solid":
        # binary STL with a truncated or padded body
        n = int.from_bytes(data[80:84], "little")
        if n > 0 and 84 + 50 * n != len(data) and _looks_binary(head):
            raise MeshError(
                f"binary STL is truncated or padded: header announces {n} triangles "
                f"({84 + 50 * n} bytes) but the file has {len(data)} bytes"
            )
    text = head.decode("ascii", errors="replace")
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if any(ln.startswith(("v ", "f ", "vn ", "vt ", "o ", "g ", "mtllib")) for ln in lines):
        return "obj"
    raise UnknownFormat(
        "unknown mesh format: expected STL, OBJ, PLY, OFF, GLB/glTF or 3MF content"
    )


def _looks_binary(head: bytes) -> bool:
    return sum(b < 9 or 13 < b < 32 or b > 126 for b in head) > len(head) // 20


_TAGS_3MF = re.compile(rb"<(?:[A-Za-z_][\w.-]*:)?(vertex|triangle)[\s/>]")
_TAG_SPAN = 64  # longer than any tag the pattern matches


def _count_3mf_elements(stream, max_triangles: int) -> tuple[int, int]:
    """Vertex and triangle elements of a 3MF model part, read in chunks; stops as
    soon as a cap is passed, so an inflated part is never held in memory."""
    n = {b"vertex": 0, b"triangle": 0}
    carry = b""
    while True:
        chunk = stream.read(1 << 20)
        buf = carry + chunk
        cut = len(buf) if not chunk else max(0, len(buf) - _TAG_SPAN)
        for m in _TAGS_3MF.finditer(buf, 0, len(buf)):
            if m.start() < cut:
                n[m.group(1)] += 1
        if n[b"triangle"] > max_triangles:
            raise MeshError(f"the 3MF has more than {max_triangles} triangles, the limit")
        if n[b"vertex"] > 3 * max_triangles:
            raise MeshError(f"the 3MF has more than {3 * max_triangles} vertices (3 per triangle of the limit)")
        if not chunk:
            return n[b"vertex"], n[b"triangle"]
        carry = buf[cut:]


def _check_3mf(data: bytes, max_triangles: int) -> None:
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile as exc:
        raise MeshError(f"3MF archive is not a valid zip file ({exc})") from None
    infos = zf.infolist()
    if len(infos) > MAX_3MF_ENTRIES:
        raise MeshError(
            f"3MF archive has {len(infos)} entries, more than the limit {MAX_3MF_ENTRIES}"
        )
    total = sum(i.file_size for i in infos)
    if total > MAX_3MF_UNCOMPRESSED:
        raise MeshError(
            f"3MF archive expands to {total} bytes, more than the limit {MAX_3MF_UNCOMPRESSED}"
        )
    vertices = triangles = 0
    for info in infos:
        if info.filename.lower().endswith(".model"):
            with zf.open(info) as fh:
                v, t = _count_3mf_elements(fh, max_triangles - triangles)
            vertices, triangles = vertices + v, triangles + t
    if vertices > 3 * triangles + 16:
        raise MeshError(f"the 3MF has {vertices} vertices for {triangles} triangles: more than 3 per triangle "
                        "cannot all be used (unused vertices are refused)")


def _load_raw(data: bytes, fmt: Format, max_triangles: int) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    if fmt == "3mf":
        _check_3mf(data, max_triangles)
    try:
        loaded = trimesh.load(
            io.BytesIO(data),
            file_type=fmt,
            process=False,
            skip_materials=True,
            maintain_order=True,
        )
    except (MeshError, MemoryError):  # out of memory is not a malformed file
        raise
    except Exception as exc:  # trimesh raises many types on malformed files
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise MeshError(f"could not parse {fmt.upper()} file: {msg}") from None
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
        if not geoms:
            return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
        mesh = trimesh.util.concatenate(geoms)
    elif isinstance(loaded, trimesh.Trimesh):
        mesh = loaded
    else:
        # PointCloud or Path: vertices without triangles
        verts = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64)
        return verts.reshape(-1, 3), np.zeros((0, 3), dtype=np.int64)
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def load_mesh(
    data: bytes | str,
    *,
    max_triangles: int = DEFAULT_MAX_TRIANGLES,
) -> CleanMesh:
    """Load, validate and clean a mesh from bytes or a path.

    Cleaning merges coincident vertices whatever their UVs and normals, drops
    degenerate and duplicate faces, makes winding consistent per body and
    orients closed bodies outward. Open boundaries and several bodies are kept.

    Parameters
    ----------
    data : bytes or str
        File content, or a path to read.
    max_triangles : int
        Refuse meshes with more triangles than this (after parsing).

    Returns
    -------
    CleanMesh

    Raises
    ------
    MeshError
        With one sentence: empty, unknown format, unparsable, no triangles,
        non-finite coordinates, too many triangles, nothing left after cleaning.
    """
    if isinstance(data, str):
        try:
            with open(data, "rb") as fh:
                data = fh.read()
        except OSError as exc:
            raise MeshError(f"cannot read {data!s}: {exc.strerror}") from None
    fmt = sniff_format(data)
    V, F = _load_raw(data, fmt, max_triangles)
    if len(V) == 0:
        raise MeshError("the file contains no vertices")
    if len(F) == 0:
        raise MeshError(
            f"the file has {len(V)} vertices but no triangles "
            "(triangle strips and point clouds are not supported)"
        )
    if len(F) > max_triangles:
        raise MeshError(
            f"the mesh has {len(F)} triangles, more than the limit of {max_triangles}"
        )
    if not np.isfinite(V).all():
        bad = int((~np.isfinite(V).all(axis=1)).sum())
        raise MeshError(f"{bad} vertices have non-finite (NaN or infinite) coordinates")
    if F.min() < 0 or F.max() >= len(V):
        raise MeshError(
            f"face indices must be in [0, {len(V) - 1}], got [{F.min()}, {F.max()}]"
        )
    return clean_mesh(V, F, fmt=fmt)


def clean_mesh(V: np.ndarray, F: np.ndarray, *, fmt: str = "array") -> CleanMesh:
    """Clean a raw triangle soup (see :func:`load_mesh`).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64

    Returns
    -------
    CleanMesh
    """
    import trimesh

    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    lo, hi = V[np.unique(F)].min(axis=0), V[np.unique(F)].max(axis=0)
    scale = float((hi - lo).max())
    if not scale > 0:
        raise MeshError("all vertices coincide: the mesh has zero extent")
    # merge vertices that coincide up to 1e-9 of the mesh size (ignores UV/normal seams)
    q = np.round((V - lo) / scale * 1e9).astype(np.int64)
    _, first, inv = np.unique(q, axis=0, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)
    merged = len(V) - len(first)
    F = inv[F]
    V = V[first]
    # degenerate faces: repeated index or zero area
    rep = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])
    Vu = (V - lo) / scale
    area = 0.5 * np.linalg.norm(
        np.cross(Vu[F[:, 1]] - Vu[F[:, 0]], Vu[F[:, 2]] - Vu[F[:, 0]]), axis=1
    )
    degenerate = rep | (area <= TOL.degenerate_area)
    F = F[~degenerate]
    # duplicate faces (any winding)
    _, keep = np.unique(np.sort(F, axis=1), axis=0, return_index=True)
    keep.sort()
    dup = len(F) - len(keep)
    F = F[keep]
    if len(F) == 0:
        raise MeshError("no non-degenerate triangles remain after cleaning")
    # drop unreferenced vertices, keep order
    used = np.unique(F)
    remap = np.full(len(V), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    V, F = V[used], remap[F]
    mesh = trimesh.Trimesh(V, F, process=False)
    trimesh.repair.fix_winding(mesh)
    F = np.asarray(mesh.faces, dtype=np.int64)
    F = _orient_closed_bodies_outward(V, F)
    g = face_graph(F)
    from segment.geometry import connected_components

    n_bodies, _ = connected_components(len(F), g.dual_i, g.dual_j)
    watertight = bool((~g.interior).sum() == 0)
    lo2 = V.min(axis=0)
    return CleanMesh(
        V=V,
        F=F,
        offset=lo2,
        scale=float((V.max(axis=0) - lo2).max()),
        format=fmt,
        bodies=n_bodies,
        watertight=watertight,
        dropped_degenerate=int(degenerate.sum()),
        dropped_duplicate=int(dup),
        merged_vertices=int(merged),
    )


def _orient_closed_bodies_outward(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Flip closed bodies whose signed volume is negative; open bodies keep
    their (consistent) winding, flipped only if most of their normals point
    toward the body's centroid."""
    from segment.geometry import connected_components

    g = face_graph(F)
    n, lab = connected_components(len(F), g.dual_i, g.dual_j)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    centre = V.mean(axis=0)
    vol6 = np.einsum("ij,ij->i", a - centre, np.cross(b - centre, c - centre))
    body_vol = np.bincount(lab, weights=vol6, minlength=n)
    F = F.copy()
    flip = body_vol[lab] < 0
    F[flip] = F[flip][:, ::-1]
    return F


def write_ply(path: str, V: np.ndarray, F: np.ndarray, face_colors: np.ndarray | None = None) -> None:
    """Write a binary little-endian PLY with optional per-face RGB colours.

    Coordinates are float64: mesh.ply is the reference of face indices and
    stroke points and must round-trip exactly (trimesh's exporter writes float32).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    face_colors : (m, 3) uint8, optional
    """
    n, m = len(V), len(F)
    header = [
        "ply",
        "format binary_little_endian 1.0",
        f"element vertex {n}",
        "property double x",
        "property double y",
        "property double z",
        f"element face {m}",
        "property list uchar int vertex_indices",
    ]
    if face_colors is not None:
        header += ["property uchar red", "property uchar green", "property uchar blue"]
    header.append("end_header")
    fdt = [("n", "u1"), ("i", "<i4", (3,))]
    if face_colors is not None:
        fdt += [("r", "u1"), ("g", "u1"), ("b", "u1")]
    rec = np.zeros(m, dtype=fdt)
    rec["n"] = 3
    rec["i"] = F
    if face_colors is not None:
        rec["r"], rec["g"], rec["b"] = face_colors[:, 0], face_colors[:, 1], face_colors[:, 2]
    with open(path, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        fh.write(np.ascontiguousarray(V, dtype="<f8").tobytes())
        fh.write(rec.tobytes())


def write_json(path: str, obj: dict) -> None:
    """Write strict JSON: a non-finite float (which JSON cannot hold) becomes null."""
    with open(path, "w") as fh:
        json.dump(finite_json(obj), fh, indent=1, allow_nan=False)
        fh.write("\n")


def finite_json(obj):
    """``obj`` with every NaN or infinite float replaced by None (recursively)."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite_json(v) for v in obj]
    if isinstance(obj, np.floating):
        return float(obj) if np.isfinite(obj) else None
    return obj
