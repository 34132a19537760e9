"""The browser viewer's data: one binary file of typed arrays plus a JSON index.

The viewer (``app/viewer/``) needs the segmented surface, the deformed
surface with its deviation and the constraint regions in one download it can
hand to WebGL without parsing: ``viewer.bin`` holds little-endian arrays
aligned to 4 bytes, ``viewer.json`` names each array's offset, dtype and
shape, plus per-segment directions and colours.

Arrays (``n`` vertices, ``m`` faces of mesh.ply, ``k`` deformed faces):

========== ========= ======== ===============================================
name       dtype     shape    meaning
========== ========= ======== ===============================================
V          float32   (n, 3)   mesh.ply vertices, input units
F          uint32    (m, 3)   mesh.ply faces
segment    uint32    (m,)     segment of each face (labels.json)
V_deformed float32   (n, 3)   deformed vertices (same indexing as V)
F_deformed uint32    (k, 3)   faces after remeshing (Sec. 6.4)
segment_d  uint32    (k,)     segment of each deformed face
deviation  float32   (n,)     |V_deformed - V| / bounding-box diagonal
no_seam    uint32    (a,)     faces of this job's no-seam regions
no_deform  uint32    (b,)     faces of this job's no-deformation regions
========== ========= ======== ===============================================

The deformed arrays are absent when the job stopped before deformation (or
ran in print mode, which does not deform).
"""

from __future__ import annotations

import json
import os

import numpy as np

#: glTF frame of preview.glb: Y up (a rotation of -90 degrees about X).
Y_UP = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]


def write_viewer_data(
    out_dir: str,
    V: np.ndarray,
    F: np.ndarray,
    segment_of_face: np.ndarray,
    directions: np.ndarray,
    colors: np.ndarray,
    unit: str,
    unit_to_m: float,
    V_deformed: np.ndarray | None = None,
    F_deformed: np.ndarray | None = None,
    segment_deformed: np.ndarray | None = None,
    no_seam: np.ndarray | None = None,
    no_deform: np.ndarray | None = None,
    input_up: str = "z",
) -> dict:
    """Write ``viewer.bin`` and ``viewer.json`` into ``out_dir``.

    Parameters
    ----------
    V : (n, 3) float64
        Vertices of mesh.ply, input units.
    F : (m, 3) int64
        Faces of mesh.ply.
    segment_of_face : (m,) int64
    directions : (S, 3) float64
        Unit direction of each segment (its piece is pulled along it).
    colors : (S, 3) uint8
        The colours of segments.ply.
    unit : str
        Unit name of the input coordinates.
    unit_to_m : float
        Metres per input unit (preview.glb is in metres).
    V_deformed : (n, 3) float64, optional
        Deformed vertices, same indexing as ``V``, input units.
    F_deformed : (k, 3) int64, optional
    segment_deformed : (k,) int64, optional
    no_seam, no_deform : (m,) bool, optional
        Constraint masks of this job.
    input_up : {"z", "y"}
        The input's up axis, the viewer's default (the user may switch).

    Returns
    -------
    dict
        The index written to viewer.json.
    """
    arrays: list[tuple[str, np.ndarray]] = [
        ("V", np.asarray(V, dtype="<f4")),
        ("F", np.asarray(F, dtype="<u4")),
        ("segment", np.asarray(segment_of_face, dtype="<u4")),
    ]
    diag = float(np.linalg.norm(V.max(0) - V.min(0))) if len(V) else 1.0
    max_dev = 0.0
    if V_deformed is not None:
        used = np.zeros(len(V), dtype=bool)
        used[F_deformed.ravel()] = True
        dev = np.where(used, np.linalg.norm(V_deformed - V, axis=1), 0.0) / diag
        max_dev = float(dev.max()) if len(dev) else 0.0
        arrays += [
            ("V_deformed", np.asarray(V_deformed, dtype="<f4")),
            ("F_deformed", np.asarray(F_deformed, dtype="<u4")),
            ("segment_d", np.asarray(segment_deformed, dtype="<u4")),
            ("deviation", dev.astype("<f4")),
        ]
    for name, mask in (("no_seam", no_seam), ("no_deform", no_deform)):
        idx = np.flatnonzero(mask) if mask is not None else np.zeros(0, dtype=np.int64)
        arrays.append((name, idx.astype("<u4")))
    index: dict = {
        "version": 1,
        "unit": unit,
        "unit_to_m": unit_to_m,
        "y_up": Y_UP,
        "input_up": input_up,
        "diagonal": diag,
        "max_deviation": max_dev,
        "vertices": int(len(V)),
        "faces": int(len(F)),
        "segments": [
            {"id": s, "direction": [float(x) for x in directions[s]], "color": [int(c) for c in colors[s]]}
            for s in range(len(directions))
        ],
        "arrays": {},
    }
    offset = 0
    with open(os.path.join(out_dir, "viewer.bin"), "wb") as fh:
        for name, a in arrays:
            a = np.ascontiguousarray(a)
            index["arrays"][name] = {"offset": offset, "dtype": a.dtype.str.lstrip("<|"), "shape": list(a.shape)}
            fh.write(a.tobytes())
            offset += a.nbytes  # every dtype is 4 bytes wide, so offsets stay aligned
    with open(os.path.join(out_dir, "viewer.json"), "w") as fh:
        json.dump(index, fh, indent=1)
    return index


def read_viewer_data(out_dir: str) -> tuple[dict, dict[str, np.ndarray]]:
    """Read back what :func:`write_viewer_data` wrote (tests, tools)."""
    with open(os.path.join(out_dir, "viewer.json")) as fh:
        index = json.load(fh)
    raw = np.fromfile(os.path.join(out_dir, "viewer.bin"), dtype=np.uint8)
    out = {}
    for name, spec in index["arrays"].items():
        dt = np.dtype("<" + spec["dtype"])
        count = int(np.prod(spec["shape"])) if spec["shape"] else 1
        out[name] = np.frombuffer(raw, dtype=dt, count=count, offset=spec["offset"]).reshape(spec["shape"])
    return index, out
