"""Test meshes for the mold checks."""

import numpy as np
import trimesh


def stacked_spheres(gap_z: float, shift_x: float = 0.0):
    """Two unit icospheres, the second ``gap_z`` above the first (centres), each
    split into an upper (+z) and a lower (-z) half: segments 0, 1 and 2, 3."""
    parts = [trimesh.creation.icosphere(3, radius=1.0),
             trimesh.creation.icosphere(3, radius=1.0).apply_translation([shift_x, 0, gap_z])]
    V = np.concatenate([p.vertices for p in parts])
    F = np.concatenate([parts[0].faces, parts[1].faces + len(parts[0].vertices)]).astype(np.int64)
    nz = trimesh.Trimesh(V, F, process=False).face_normals[:, 2]
    seg = (nz < 0).astype(np.int64) + 2 * (np.arange(len(F)) >= len(parts[0].faces))
    D = np.array([[0, 0, 1.0], [0, 0, -1.0], [0, 0, 1.0], [0, 0, -1.0]])
    return V, F, seg, D
