r"""The segmentation energy of Sec. 5.1 (Eq. 5-7) on the face graph.

E(l) = sum_f E_f(l_f) + sum_{(i,j)} E_ij(l_i, l_j) + lambda |{labels used}|

* Unary (Eq. 6): 0 when face f lies in face set l_f, infinite otherwise. The
  optimizer only ever offers a face the labels whose set contains it, so the
  unary term is enforced by construction and checked in :func:`check_labeling`.
* Pairwise (Eq. 7), for faces i, j sharing an interior edge e with labels
  a = l_i != b = l_j: infinite when i or j is marked (flipped or occluded) in
  L_a or in L_b (where it is a member), infinite when the shell constraint
  fails, and the edge length |e| otherwise. Equal labels cost 0. Mesh-boundary
  edges are not graph edges, so they are never seams.
* Label cost lambda per distinct label.

Shell constraint (Sec. 3.1, Eq. 4) and its sign
-----------------------------------------------
Let the seam edge e separate face i (label a, direction d_a) from face j
(label b, direction d_b). Let t_i be the unit tangent of face i at e: in i's
plane, perpendicular to e, pointing *out of* i, i.e. away from i's third
vertex (Eq. 2: t = n x (v_j1 - v_j2) for the counter-clockwise triangle
(j0, j1, j2) at edge (j1, j2)). Define t_j likewise.

Mold pieces sit on the outer side of the surface and piece a is pulled off
along +d_a. Near e the two pieces meet in a contact wall extruded from e
outwards; for a flat seam (surface y = 0, i at x < 0, j at x > 0, normals +y)
the wall is the plane x = 0 and its normal pointing from piece a into piece b
is m = +x = t_i = -t_j. Translating piece a by s d_a (s > 0) moves it into
piece b iff d_a . m > 0, so piece a comes free iff d_a . m <= 0, i.e.
d_a . t_j >= 0. Symmetrically piece b, moving along d_b, leaves piece a iff
d_b . m >= 0, i.e. d_b . t_i >= 0. Hence the seam is valid iff

    d_b . t_i >= 0   and   d_a . t_j >= 0            (Eq. 4)

each direction tested against the *other* face's outward tangent. The
opposite pairing d_a . t_i >= 0 (Sec. 3.1's (C3) read with a segment's own
tangent) is the condition for a milled part's side walls to be visible from
its own tool, and it interlocks mold pieces: a sphere cut at the equator
with d = +z above and -z below satisfies Eq. 4 (t of the upper face points
down, d_b = -z) and fails the (C3) pairing. ``tests/test_energy.py`` checks
both cases on a two-piece configuration.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Literal

import numba as nb
import numpy as np

from segment.facesets import FaceSets, row_counts
from segment.geometry import (
    TOL,
    FaceGraph,
    edge_lengths,
    face_normals_areas,
    incidence_csr,
    winding_edge_vectors,
)

ShellConstraint = Literal["wall", "eq4", "c3", "none"]
#: Height fields (C1, C2; Sec. 3) or overhang-limited segments (Sec. 8.5, print).
SegmentKind = Literal["height_field", "overhang"]
_EMPTY_BOOL = np.zeros(0, dtype=np.bool_)
_EMPTY_F64 = np.zeros(0, dtype=np.float64)
_SHELL_CODE = {"none": 0, "eq4": 1, "c3": 2, "wall": 3}


def transpose_sets(indptr: np.ndarray, members: np.ndarray, marked: np.ndarray, m: int,
                   workers: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Face-major CSR of a label-major incidence (labels increasing per face).

    Parameters
    ----------
    indptr : (L + 1,) int64
        Label-major row pointers.
    members : (nnz,) int32 or int64
        Faces of each label, increasing within a label.
    marked : (nnz,) bool
    m : int
        Faces.
    workers : int
        Threads, each over its own range of faces of about equal nnz.

    Returns
    -------
    fptr : (m + 1,) int64
    labels : (nnz,) int32
        The labels of each face, increasing.
    marked : (nnz,) bool
        Aligned with ``labels``.
    """
    fptr = _face_counts(members, m)
    nnz = members.shape[0]
    lab = np.empty(nnz, dtype=np.int32)  # labels < 2^31; halves the problem's largest array
    mk = np.empty(nnz, dtype=np.bool_)
    cuts = np.unique(np.searchsorted(fptr, np.linspace(0, nnz, max(1, workers) + 1), side="left").clip(0, m))
    cuts[0], cuts[-1] = 0, m
    spans = [(int(lo), int(hi)) for lo, hi in zip(cuts[:-1], cuts[1:], strict=True) if hi > lo]

    def part(span: tuple[int, int]) -> None:
        _transpose_range(indptr, members, marked, fptr, span[0], span[1], lab, mk)

    if len(spans) > 1:
        with ThreadPoolExecutor(len(spans)) as ex:
            list(ex.map(part, spans))
    elif spans:
        part(spans[0])
    return fptr, lab, mk


@nb.njit(cache=True, inline="always")
def _lower_bound(a, lo, hi, x):
    """First position p in [lo, hi) of the sorted run ``a[lo:hi]`` with a[p] >= x (hi if none)."""
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@nb.njit(cache=True, nogil=True)
def _face_counts(members, m):
    """(m + 1,) int64 row pointers of the face-major transpose."""
    fptr = np.zeros(m + 1, dtype=np.int64)
    for p in range(members.shape[0]):
        fptr[members[p] + 1] += 1
    for f in range(m):
        fptr[f + 1] += fptr[f]
    return fptr


@nb.njit(cache=True, nogil=True)
def _transpose_range(indptr, members, marked, fptr, f0, f1, lab, mk):
    """The transpose's rows of faces [f0, f1): a counting sort, blocked by face
    range so that the scattered writes stay in cache; each label's
    (increasing) members are consumed block by block through a cursor that
    starts at its first member >= f0. At 400k faces x 4,200 sets (127 M
    incidences) this is several times faster than one pass of random writes."""
    L = indptr.shape[0] - 1
    nnz = members.shape[0]
    fill = fptr[f0:f1].copy()
    cur = np.empty(L, dtype=np.int64)
    for lb in range(L):
        cur[lb] = _lower_bound(members, indptr[lb], indptr[lb + 1], f0)
    block = max(64, (1 << 18) // max(1, nnz // max(1, fptr.shape[0] - 1)))  # about 2 MB of output per block
    for lo in range(f0, f1, block):
        hi = min(f1, lo + block)
        for lb in range(L):
            p, end = cur[lb], indptr[lb + 1]
            while p < end and members[p] < hi:
                f = members[p]
                q = fill[f - f0]
                lab[q] = lb
                mk[q] = marked[p]
                fill[f - f0] = q + 1
                p += 1
            cur[lb] = p


def _marked_rows(indptr: np.ndarray, members: np.ndarray, marked: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """CSR (indptr, members) of the marked entries of a label-major incidence
    (members int32, as the face sets')."""
    return row_counts(indptr, marked.view(np.uint8)), members[marked].astype(np.int32, copy=False)


@nb.njit(cache=True, inline="always")
def _find(indptr, labs, f, lab):
    """Position of label ``lab`` in face f's sorted label row, or -1."""
    lo = _lower_bound(labs, indptr[f], indptr[f + 1], lab)
    if lo < indptr[f + 1] and labs[lo] == lab:
        return lo
    return -1


@nb.njit(cache=True)
def _lookup(indptr, labs, marked, faces, labels, member_out, marked_out):
    for k in range(len(faces)):
        pos = _find(indptr, labs, faces[k], labels[k])
        member_out[k] = pos >= 0
        marked_out[k] = pos >= 0 and marked[pos]


@nb.njit(cache=True, inline="always")
def _dot3(u, v):
    """Dot product of two 3-tuples."""
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


@nb.njit(cache=True, inline="always")
def _side_angle(d, t, n):
    """Angle of d, in the plane orthogonal to the edge, from the face's surface
    ray -t toward its normal n; 0 when d runs along the edge, in [0, pi]."""
    x, y = -_dot3(d, t), _dot3(d, n)
    if x * x + y * y < 1e-18:
        return 0.0
    a = np.arctan2(y, x)
    if a < 0.0:  # below the face's plane (C1 excludes it; rounding): worst side
        return 0.0 if a > -0.5 * np.pi else np.pi
    return a


@nb.njit(cache=True, inline="always")
def _wall_fails(eps, dla, dlb, tie, tje, ev):
    """The contact-wall form of the shell constraint on one seam edge.

    ``ev`` is the edge vector along face i's winding. In the plane orthogonal
    to the edge, the outer side spans the angle theta from face i's surface
    ray -t_i to face j's -t_j. Piece a pulled along d_a sweeps the wedge from
    -t_i to d_a (angle psi_a), piece b the wedge from d_b to -t_j (psi_b);
    they neither overlap nor block each other iff psi_a + psi_b <= theta, and
    then a wall between d_a and d_b lets both slide off (Eq. 4 is the case of
    a wall along the normal of a flat seam)."""
    ln = np.sqrt(_dot3(ev, ev))
    if ln == 0.0:
        return False
    w = (ev[0] / ln, ev[1] / ln, ev[2] / ln)
    ni = (tie[1] * w[2] - tie[2] * w[1], tie[2] * w[0] - tie[0] * w[2], tie[0] * w[1] - tie[1] * w[0])
    nj = (w[1] * tje[2] - w[2] * tje[1], w[2] * tje[0] - w[0] * tje[2], w[0] * tje[1] - w[1] * tje[0])
    th = np.arctan2(-_dot3(tje, ni), _dot3(tje, tie))
    if th <= 0.0:
        th += 2.0 * np.pi
    return _side_angle(dla, tie, ni) + _side_angle(dlb, tje, nj) > th + eps


@nb.njit(cache=True, inline="always")
def _shell_fails_dots(shell, eps, dla, dlb, tie, tje, ev):
    """The shell constraint from 3-tuples: the directions of labels la (face i)
    and lb (face j), the outward tangents ``tie`` of face i and ``tje`` of
    face j, and the edge vector ``ev`` along face i's winding. Codes: 0 (mill)
    never fails; 1 Eq. 4, d_b . t_i >= 0 and d_a . t_j >= 0; 2 the (C3)
    pairing with the own tangents; 3 the contact-wall form
    (:func:`_wall_fails`)."""
    if shell == 0:
        return False
    if shell == 3:
        return _wall_fails(eps, dla, dlb, tie, tje, ev)
    if shell == 1:
        x, y = _dot3(dlb, tie), _dot3(dla, tje)
    else:
        x, y = _dot3(dla, tie), _dot3(dlb, tje)
    return x < -eps or y < -eps


@nb.njit(cache=True, inline="always")
def _shell_fails(ed, la, lb, ti, tj, ev, D, shell, eps):
    """:func:`_shell_fails_dots` on dual edge ``ed`` with labels la (face ei)
    and lb (face ej)."""
    if shell == 0:
        return False
    return _shell_fails_dots(
        shell,
        eps,
        (D[la, 0], D[la, 1], D[la, 2]),
        (D[lb, 0], D[lb, 1], D[lb, 2]),
        (ti[ed, 0], ti[ed, 1], ti[ed, 2]),
        (tj[ed, 0], tj[ed, 1], tj[ed, 2]),
        (ev[ed, 0], ev[ed, 1], ev[ed, 2]),
    )


@nb.njit(cache=True)
def _wall_fails_many(DA, DB, TI, TJ, EV, eps, out):
    for k in range(DA.shape[0]):
        out[k] = _wall_fails(eps, (DA[k, 0], DA[k, 1], DA[k, 2]), (DB[k, 0], DB[k, 1], DB[k, 2]),
                             (TI[k, 0], TI[k, 1], TI[k, 2]), (TJ[k, 0], TJ[k, 1], TJ[k, 2]),
                             (EV[k, 0], EV[k, 1], EV[k, 2]))


def wall_shell_fails(DA: np.ndarray, DB: np.ndarray, TI: np.ndarray, TJ: np.ndarray, EV: np.ndarray,
                     eps: float) -> np.ndarray:
    """(k,) bool: the contact-wall shell constraint fails at each seam edge.

    Parameters
    ----------
    DA, DB : (k, 3) float64
        Unit directions of the pieces on face i's and face j's side.
    TI, TJ : (k, 3) float64
        Outward unit tangents of faces i and j at the edge (Eq. 2).
    EV : (k, 3) float64
        The edge vector along face i's winding.
    eps : float
        Angle slack, radians.
    """
    out = np.zeros(len(DA), dtype=np.bool_)
    args = [np.ascontiguousarray(x, dtype=np.float64) for x in (DA, DB, TI, TJ, EV)]
    _wall_fails_many(*args, float(eps), out)
    return out


@nb.njit(cache=True, inline="always")
def _hard_term(ed, la, lb, ei, ej, ti, tj, ev, D, indptr, labs, marked, shell, eps):
    """C2/C3 (a marked face on the seam) or the shell constraint (Eq. 4) on
    dual edge ``ed`` between different labels la (face ei) and lb (face ej)."""
    i, j = ei[ed], ej[ed]
    for f in (i, j):
        for lab in (la, lb):
            pos = _find(indptr, labs, f, lab)
            if pos >= 0 and marked[pos]:
                return True
    return _shell_fails(ed, la, lb, ti, tj, ev, D, shell, eps)


@nb.njit(cache=True)
def _pairwise_hard(e, a, b, ei, ej, ti, tj, ev, D, indptr, labs, marked, shell, eps, out):
    for k in range(len(e)):
        out[k] = a[k] != b[k] and _hard_term(e[k], a[k], b[k], ei, ej, ti, tj, ev, D, indptr, labs, marked, shell,
                                             eps)


@dataclass(frozen=True)
class EnergyOptions:
    """Options of the segmentation energy.

    Attributes
    ----------
    label_cost : float
        lambda, cost per label used, unit-cube units (default 1000, Sec. 8.1).
    kind : {"height_field", "overhang"}
        "height_field" (default): C2 marks are hard seam terms and the seam
        cost is the edge length (Eq. 5-6). "overhang" (print, Sec. 8.5): no
        hard pairwise terms at all and seam cost Eq. 18, (d_a . e)^2 +
        (d_b . e)^2, favouring planar bases orthogonal to the directions;
        ``shell`` is ignored.
    shell : {"wall", "eq4", "c3", "none"}
        The shell constraint between neighbouring segments: "wall" (default)
        admits a seam where some contact wall lets both mold pieces slide
        off (:func:`_wall_fails`); "eq4" the paper's Eq. 4 (walls along the
        surface normal); "none" drops it (milled parts need C1/C2 only);
        "c3" uses the own-tangent pairing d_a . t_i >= 0 (for comparison
        only: it interlocks molds).
    """

    label_cost: float = 1000.0
    kind: SegmentKind = "height_field"
    shell: ShellConstraint = "wall"

    @property
    def shell_code(self) -> int:
        """The compiled kernels' code of the shell constraint (0 where none applies)."""
        return 0 if self.kind == "overhang" else _SHELL_CODE[self.shell]


@dataclass(frozen=True)
class Energy:
    """Energy of a labeling, split in parts (unit-cube scale).

    Attributes
    ----------
    seam : float
        Summed length of finite seam edges.
    label_cost : float
        lambda times the number of labels used.
    hard_violations : int
        Seam edges with infinite cost (plus faces whose label set lacks
        their label, which the optimizer never produces).
    """

    seam: float
    label_cost: float
    hard_violations: int

    @property
    def total(self) -> float:
        """Finite part; infinite when a hard constraint is violated."""
        return float("inf") if self.hard_violations else self.seam + self.label_cost

    def key(self) -> tuple[int, float]:
        """Lexicographic comparison key: fewer violations first, then cost."""
        return (self.hard_violations, self.seam + self.label_cost)


#: Search weight of a violated no-seam edge, in automatic hard violations (see
#: :meth:`SegmentationProblem.hard_weight`).
USER_PRIORITY = 64


class SegmentationProblem:
    """Precomputed data of Eq. 5 for one mesh and its face sets.

    Parameters
    ----------
    V : (n, 3) float64
        Unit-cube vertices.
    F : (m, 3) int64
    g : FaceGraph
    facesets : FaceSets
    options : EnergyOptions
    no_seam : (m,) bool, optional
        Faces that no seam may touch (user constraint, Sec. 5.3): an edge of
        such a face between different labels is a hard term.
    edge_weight : (e,) float64, optional
        Factor on each dual edge's seam cost, aligned with ``g.dual_i``
        (hidden seams: accessibility ** power).

    Attributes
    ----------
    ei, ej : (e,) int64
        Faces of each dual edge.
    length : (e,) float64
        Shared edge length.
    ti, tj : (e, 3) float64
        Outward tangents of faces ei, ej at the shared edge.
    D : (L, 3) float64
        Label directions.
    marked_indptr : (L + 1,) int64
    marked_members : (k,) int32
        The flipped or occluded members of each face set (CSR, increasing).
    face_indptr : (m + 1,) int64
    face_labels : (nnz,) int32
        The labels of each face's sets (CSR by face, increasing).
    face_label_marked : (nnz,) bool
        Aligned with ``face_labels``: marked in that set.
    big : float
        The finite stand-in for infinity in graph cuts; larger than any
        finite energy this problem can have.
    """

    def __init__(
        self,
        V: np.ndarray,
        F: np.ndarray,
        g: FaceGraph,
        facesets: FaceSets,
        options: EnergyOptions,
        no_seam: np.ndarray | None = None,
        edge_weight: np.ndarray | None = None,
    ):
        self.options = options
        # (e,) float64 or None: factor on each dual edge's seam cost (hidden seams)
        self.edge_weight = None if edge_weight is None else np.asarray(edge_weight, dtype=np.float64)
        # (m,) bool or None: faces no seam may touch (Sec. 5.3)
        self.no_seam = None if no_seam is None or not np.any(no_seam) else np.asarray(no_seam, dtype=bool)
        self.m = len(F)
        self.L = facesets.n_labels
        self.D = facesets.label_directions
        self.facesets = facesets
        self.ei, self.ej = g.dual_i, g.dual_j
        E = g.edges[g.dual_edge]
        self.length = edge_lengths(V, E)
        # along face ei's winding (the contact-wall shell constraint needs the side)
        self.edge_vec = winding_edge_vectors(V, F, self.ei, E)
        N, self.face_area = face_normals_areas(V, F)
        self.ti = outward_tangent(V, F, N, self.ei, E)
        self.tj = outward_tangent(V, F, N, self.ej, E)
        # per-face label lists (CSR by face, labels increasing) for membership /
        # mark lookups: a counting-sort transpose of the face sets, O(nnz)
        self.face_indptr, self.face_labels, self.face_label_marked = transpose_sets(
            facesets.members_indptr, facesets.members, facesets.marked, self.m
        )
        self.D = np.ascontiguousarray(self.D)
        # the marked members of each face set (CSR like the members): a move
        # that needs only the marks scatters these, a few per cent of the members
        self.marked_indptr, self.marked_members = _marked_rows(
            facesets.members_indptr, facesets.members, facesets.marked
        )
        # incident dual edges per face (CSR)
        self.fe_indptr, self.fe = incidence_csr(self.ei, self.ej, self.m)
        self.big = 10.0 * (float(self.length.sum()) + options.label_cost * max(1, min(self.L, self.m))) + 1.0
        # the fine level of this problem and each edge's fine dual edge (the
        # expansion kernels serve fine and coarse problems alike)
        self.fine = self
        self.fine_e = np.arange(len(self.ei), dtype=np.int64)

    def with_options(self, **changes) -> SegmentationProblem:
        """The same problem with some :class:`EnergyOptions` changed (a shallow
        copy sharing every array; the options only select kernel modes)."""
        import copy
        import dataclasses

        q = copy.copy(self)
        q.options = dataclasses.replace(self.options, **changes)
        q.fine = q
        return q

    def edge_kernel_args(self) -> tuple:
        """Fine-level arrays of the pairwise term, as the compiled kernels take them:
        ``(ei, ej, ti, tj, D, shell code, eps, no_seam, edge_weight, length,
        edge_vec, print mode, user priority)``; unused ones are empty."""
        return (
            self.ei,
            self.ej,
            self.ti,
            self.tj,
            self.D,
            self.options.shell_code,
            TOL.front_dot,
            _EMPTY_BOOL if self.no_seam is None else self.no_seam,
            _EMPTY_F64 if self.edge_weight is None else self.edge_weight,
            self.length,
            self.edge_vec,
            self.options.kind == "overhang",
            USER_PRIORITY,
        )

    # -- lookups ---------------------------------------------------------
    def lookup(self, faces: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Membership and mark of (face, label) pairs.

        Parameters
        ----------
        faces, labels : (k,) int64

        Returns
        -------
        member : (k,) bool
        marked : (k,) bool
            False where not a member.
        """
        member = np.empty(len(faces), dtype=np.bool_)
        marked = np.empty(len(faces), dtype=np.bool_)
        _lookup(
            self.face_indptr,
            self.face_labels,
            self.face_label_marked,
            np.ascontiguousarray(faces, dtype=np.int64),
            np.ascontiguousarray(labels, dtype=np.int64),
            member,
            marked,
        )
        return member, marked

    def pairwise_hard(self, e: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Which dual edges ``e`` would be infinite with labels a (face ei) and b (face ej).

        Parameters
        ----------
        e : (k,) int64
            Dual edge indices.
        a, b : (k,) int64
            Labels of ``ei[e]`` and ``ej[e]``; equal labels are never hard.

        Returns
        -------
        (k,) bool
        """
        out = np.zeros(len(e), dtype=np.bool_)
        if self.options.kind != "overhang":  # no C2/C3 terms (Sec. 8.5)
            _pairwise_hard(
                np.ascontiguousarray(e, dtype=np.int64),
                np.ascontiguousarray(a, dtype=np.int64),
                np.ascontiguousarray(b, dtype=np.int64),
                self.ei,
                self.ej,
                self.ti,
                self.tj,
                self.edge_vec,
                self.D,
                self.face_indptr,
                self.face_labels,
                self.face_label_marked,
                self.options.shell_code,
                TOL.front_dot,
                out,
            )
        if self.no_seam is not None:
            e = np.asarray(e, dtype=np.int64)
            out |= (np.asarray(a) != np.asarray(b)) & (self.no_seam[self.ei[e]] | self.no_seam[self.ej[e]])
        return out

    def seam_cost(self, e: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Finite cost of dual edges ``e`` as seams between labels a and b: (k,) float64.

        The shared edge length (Eq. 6), or Eq. 18 in print mode.
        """
        if self.options.kind == "overhang":
            ev = self.edge_vec[e]
            c = np.einsum("ij,ij->i", ev, self.D[a]) ** 2 + np.einsum("ij,ij->i", ev, self.D[b]) ** 2
        else:
            c = self.length[e]
        return c if self.edge_weight is None else c * self.edge_weight[e]

    def hard_weight(self, e: np.ndarray) -> np.ndarray:
        """(k,) int64 weight of a hard violation on dual edges ``e`` in the search:
        :data:`USER_PRIORITY` where the edge touches a no-seam region, else 1.

        Every hard term is infinite in the energy; the weights only rank
        unavoidable violations, so that the optimizer gives up an automatic
        constraint (occlusion, shell) before the user's explicit one. Reports
        count violations unweighted.
        """
        if self.no_seam is None:
            return np.ones(len(e), dtype=np.int64)
        return np.where(self.no_seam[self.ei[e]] | self.no_seam[self.ej[e]], USER_PRIORITY, 1).astype(np.int64)

    def hard_score(self, labels: np.ndarray) -> int:
        """Weighted count of the hard violations of ``labels`` (see :meth:`hard_weight`)."""
        e = np.flatnonzero(labels[self.ei] != labels[self.ej])
        hard = self.pairwise_hard(e, labels[self.ei[e]], labels[self.ej[e]])
        member, _ = self.lookup(np.arange(self.m), labels)
        return int(self.hard_weight(e[hard]).sum() + (~member).sum())

    def energy(self, labels: np.ndarray) -> Energy:
        """Energy of a full labeling, recomputed from scratch.

        Parameters
        ----------
        labels : (m,) int64
            Label per face.
        """
        e = np.arange(len(self.ei))
        a, b = labels[self.ei], labels[self.ej]
        seam = a != b
        hard = self.pairwise_hard(e[seam], a[seam], b[seam])
        member, _ = self.lookup(np.arange(self.m), labels)
        n_used = len(np.unique(labels))
        return Energy(
            seam=float(self.seam_cost(e[seam], a[seam], b[seam])[~hard].sum()),
            label_cost=self.options.label_cost * n_used,
            hard_violations=int(hard.sum() + (~member).sum()),
        )


def outward_tangent(V, F, N, faces, E):
    """Unit tangent of each face at edge E, in its plane, pointing away from its third vertex."""
    a, b = V[E[:, 0]], V[E[:, 1]]
    t = np.cross(N[faces], b - a)
    nrm = np.linalg.norm(t, axis=1)
    t = t / np.where(nrm > 0, nrm, 1.0)[:, None]
    Ff = F[faces]
    third = np.where(
        (Ff[:, 0] != E[:, 0]) & (Ff[:, 0] != E[:, 1]),
        Ff[:, 0],
        np.where((Ff[:, 1] != E[:, 0]) & (Ff[:, 1] != E[:, 1]), Ff[:, 1], Ff[:, 2]),
    )
    away = np.einsum("ij,ij->i", t, V[third] - a) > 0
    t[away] *= -1.0
    return t


@dataclass(frozen=True)
class Violations:
    """Hard-constraint violations of a labeling, by location.

    Attributes
    ----------
    seam_edges : (k,) int64
        Dual-edge indices whose seam cost is infinite.
    seam_faces : (k, 2) int64
        The two faces of each such edge.
    unary_faces : (u,) int64
        Faces whose label's face set does not contain them.
    """

    seam_edges: np.ndarray
    seam_faces: np.ndarray
    unary_faces: np.ndarray

    @property
    def count(self) -> int:
        return int(len(self.seam_edges) + len(self.unary_faces))


def check_labeling(problem: SegmentationProblem, labels: np.ndarray) -> Violations:
    """List every hard-constraint violation of ``labels`` (never hidden)."""
    e = np.arange(len(problem.ei))
    a, b = labels[problem.ei], labels[problem.ej]
    s = a != b
    hard = problem.pairwise_hard(e[s], a[s], b[s])
    bad = e[s][hard]
    member, _ = problem.lookup(np.arange(problem.m), labels)
    return Violations(
        seam_edges=bad,
        seam_faces=np.stack([problem.ei[bad], problem.ej[bad]], 1),
        unary_faces=np.flatnonzero(~member),
    )
