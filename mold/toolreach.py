"""What a 3-axis machinist needs to know of a part before choosing tools.

For a part in its machine frame (tool axis +Z, see
:func:`mold.pieces.machine_transform`): the smallest concave radius of the
milled surface (a ball-end tool larger than it cannot reach the bottom of that
valley), the steepest wall (degrees from horizontal; 90 is vertical), the cut
depth and the material left under the deepest cut. Radii are estimated per
concave edge as the mean altitude of its two triangles over the edge, divided
by the angle between their normals (the length over which the normal turns);
on a regular grid over a circular trough this is the trough's radius.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from segment.geometry import face_graph, face_normals_areas

#: Faces whose normal is within this of horizontal-facing (n_z below it) are walls, not milled surface.
WALL_NZ = 1e-3
#: Edges bending less than this (radians) count as flat.
FLAT_ANGLE = 1e-3
#: Concave edges bending more than this (radians) are sharp inside corners: radius 0.
SHARP_ANGLE = float(np.radians(20.0))


@dataclass(frozen=True)
class ToolReach:
    """Tool-reach figures of one part (machine frame, input units).

    Attributes
    ----------
    min_concave_radius : float or None
        Smallest concave radius of the milled surface: 0 at a sharp inside
        corner (an edge bending more than :data:`SHARP_ANGLE`), None when
        nothing is concave.
    sharp_concave_edges : int
        Edges of such inside corners (a tool leaves its own radius there).
    steepest_wall_deg : float
        Steepest milled face, degrees from horizontal.
    cut_depth : float
        Height range of the milled surface.
    base_thickness : float
        Stock left under the deepest point of the milled surface.
    """

    min_concave_radius: float | None
    sharp_concave_edges: int
    steepest_wall_deg: float
    cut_depth: float
    base_thickness: float


def tool_reach(V: np.ndarray, F: np.ndarray) -> ToolReach:
    """Tool-reach figures of a part.

    Parameters
    ----------
    V : (n, 3) float64
        Vertices in the machine frame (tool axis +Z, stock bottom at z = 0).
    F : (m, 3) int64
        Outward triangles of the part (closed, or the milled surface alone).
    """
    N, A = face_normals_areas(V, F)
    milled = (N[:, 2] > WALL_NZ) & (A > 0)
    if not milled.any():
        return ToolReach(None, 0, 90.0, 0.0, 0.0)
    g = face_graph(F)
    both = milled[g.dual_i] & milled[g.dual_j]
    i, j, e = g.dual_i[both], g.dual_j[both], g.edges[g.dual_edge[both]]
    C = V[F].mean(axis=1)
    angle = np.arccos(np.clip(np.einsum("ij,ij->i", N[i], N[j]), -1.0, 1.0))
    concave = (np.einsum("ij,ij->i", C[j] - C[i], N[j] - N[i]) < 0) & (angle > FLAT_ANGLE)
    length = np.linalg.norm(V[e[:, 1]] - V[e[:, 0]], axis=1)
    altitude = (A[i] + A[j]) / np.maximum(length, 1e-300)  # mean of 2 area / |e| over the two faces
    radius = altitude[concave] / angle[concave]
    sharp = int((angle[concave] > SHARP_ANGLE).sum())
    z = V[np.unique(F[milled])][:, 2]
    steep = float(np.degrees(np.arccos(np.clip(N[milled, 2], -1.0, 1.0))).max())
    smallest = 0.0 if sharp else (float(radius.min()) if len(radius) else None)
    return ToolReach(smallest, sharp, steep, float(z.max() - z.min()), float(z.min() - V[:, 2].min()))
