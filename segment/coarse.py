"""Coarse graph of face clusters for multilevel alpha-expansion (Sec. 5.2, made fast).

Full-resolution expansion on a 400k-face mesh with hundreds of labels costs a
minute per sweep. The optimizer therefore first runs expansion on clusters of
about ``size`` adjacent faces and then refines on the faces near the seams
(:mod:`segment.expansion`).

A cluster may take label l only if every one of its faces may (its label set
is the intersection of its faces' label sets), so every coarse labeling is a
valid fine labeling. Clusters grow by breadth-first search from seeds and
accept a neighbour only while the intersection keeps at least ``keep`` of its
labels (and never becomes empty). The coarse problem's edges are the fine dual
edges between different clusters, with the fine pairwise terms, so the
energy of a coarse labeling is exactly the fine energy of its expansion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from segment.energy import Energy, SegmentationProblem, transpose_sets
from segment.facesets import FaceSets
from segment.geometry import group_by_key, incidence_csr


@nb.njit(cache=True)
def _grow(m, L, fe_indptr, fe, ei, ej, face_indptr, face_labels, order, size, keep):
    cluster = np.full(m, -1, dtype=np.int64)
    stamp = np.full(L, -1, dtype=np.int64)
    tmp = np.full(L, -1, dtype=np.int64)
    inter = np.empty(L, dtype=np.int64)
    queue = np.empty(m, dtype=np.int64)
    ncl = 0
    for seed in order:
        if cluster[seed] >= 0:
            continue
        cid = ncl
        ncl += 1
        cnt = 0
        for p in range(face_indptr[seed], face_indptr[seed + 1]):
            lab = face_labels[p]
            stamp[lab] = cid
            inter[cnt] = lab
            cnt += 1
        cluster[seed] = cid
        head, tail, n_in = 0, 1, 1
        queue[0] = seed
        while head < tail and n_in < size:
            f = queue[head]
            head += 1
            for q in range(fe_indptr[f], fe_indptr[f + 1]):
                e = fe[q]
                g = ej[e] if ei[e] == f else ei[e]
                if cluster[g] >= 0:
                    continue
                common = 0
                for p in range(face_indptr[g], face_indptr[g + 1]):
                    if stamp[face_labels[p]] == cid:
                        common += 1
                if common == 0 or common < keep * cnt:
                    continue
                for p in range(face_indptr[g], face_indptr[g + 1]):
                    tmp[face_labels[p]] = cid
                k = 0
                for r in range(cnt):
                    lab = inter[r]
                    if tmp[lab] == cid:
                        inter[k] = lab
                        k += 1
                    else:
                        stamp[lab] = -1
                cnt = k
                for p in range(face_indptr[g], face_indptr[g + 1]):
                    tmp[face_labels[p]] = -1
                cluster[g] = cid
                queue[tail] = g
                tail += 1
                n_in += 1
                if n_in >= size:
                    break
        for r in range(cnt):
            stamp[inter[r]] = -1
    return cluster, ncl


@nb.njit(cache=True)
def _cluster_label_sets(of_face, ncl, face_indptr, face_labels, face_marked, L):
    """Labels every face of a cluster may take (the intersection), per cluster.

    Returns ``indptr (L + 1,), clusters, marked``: label-major CSR of the
    clusters that may take each label (increasing), and whether any face of
    the cluster is marked for it. O(nnz) with one counter per label.
    """
    m = of_face.shape[0]
    start, faces = group_by_key(ncl, of_face, np.arange(m))
    cnt = np.zeros(L, dtype=np.int64)
    mk = np.zeros(L, dtype=np.bool_)
    touched = np.empty(L, dtype=np.int64)
    cap = 16
    for c in range(ncl):
        f0 = faces[start[c]]
        cap += face_indptr[f0 + 1] - face_indptr[f0]
    ck = np.empty(cap, dtype=np.int64)
    lab = np.empty(cap, dtype=np.int64)
    cm = np.empty(cap, dtype=np.bool_)
    n = 0
    for c in range(ncl):
        size = start[c + 1] - start[c]
        nt = 0
        for q in range(start[c], start[c + 1]):
            f = faces[q]
            for p in range(face_indptr[f], face_indptr[f + 1]):
                lb = face_labels[p]
                if cnt[lb] == 0:
                    touched[nt] = lb
                    nt += 1
                cnt[lb] += 1
                if face_marked[p]:
                    mk[lb] = True
        for t in range(nt):
            lb = touched[t]
            if cnt[lb] == size:
                ck[n] = c
                lab[n] = lb
                cm[n] = mk[lb]
                n += 1
            cnt[lb] = 0
            mk[lb] = False
    # label-major, clusters ascending within each label (t runs over c in order)
    indptr, order = group_by_key(L, lab[:n], np.arange(n))
    clusters = ck[order]
    marked = cm[order]
    return indptr, clusters, marked


@dataclass(frozen=True)
class Clusters:
    """Face clusters.

    Attributes
    ----------
    of_face : (m,) int64
        Cluster id per face, in [0, n).
    n : int
    """

    of_face: np.ndarray
    n: int


def cluster_faces(problem: SegmentationProblem, size: int = 48, keep: float = 0.5) -> Clusters:
    """Grow clusters of about ``size`` faces whose label sets stay large.

    Parameters
    ----------
    problem : SegmentationProblem
    size : int
        Faces per cluster at most.
    keep : float
        A neighbour joins only if the intersection keeps at least this
        fraction of its labels.
    """
    order = np.arange(problem.m, dtype=np.int64)
    of_face, n = _grow(problem.m, problem.L, problem.fe_indptr, problem.fe, problem.ei, problem.ej,
                       problem.face_indptr, problem.face_labels, order, int(size), float(keep))
    return Clusters(of_face, int(n))


class CoarseProblem:
    """The segmentation problem on clusters (same interface as the fine one for expansion).

    Parameters
    ----------
    fine : SegmentationProblem
    clusters : Clusters
    """

    def __init__(self, fine: SegmentationProblem, clusters: Clusters):
        c = clusters.of_face
        self.fine, self.clusters = fine, clusters
        self.options, self.L, self.D, self.big = fine.options, fine.L, fine.D, fine.big
        self.m = clusters.n
        # the fine edges between clusters, those between the same two
        # clusters consecutive (a move merges them into one graph edge)
        cross = np.flatnonzero(c[fine.ei] != c[fine.ej])
        ci, cj = c[fine.ei[cross]], c[fine.ej[cross]]
        self.fine_e = cross[np.lexsort((np.maximum(ci, cj), np.minimum(ci, cj)))]
        self.ei, self.ej = c[fine.ei[self.fine_e]], c[fine.ej[self.fine_e]]
        self.length = fine.length[self.fine_e]
        self.face_area = np.bincount(c, weights=fine.face_area, minlength=self.m)
        self.fe_indptr, self.fe = incidence_csr(self.ei, self.ej, self.m)
        # label sets of clusters: the labels all its faces may take; a cluster
        # counts as marked for l if any of its faces is (greedy scoring only)
        indptr, members, marked = _cluster_label_sets(c, self.m, fine.face_indptr, fine.face_labels,
                                                      fine.face_label_marked, self.L)
        self.face_indptr, self.face_labels, self.face_label_marked = transpose_sets(indptr, members, marked, self.m)
        fs = fine.facesets
        self.facesets = FaceSets(
            label_directions=fs.label_directions, direction_index=fs.direction_index, sampled=fs.sampled,
            members_indptr=indptr, members=members, marked=marked,
            **{k: getattr(fs, k) for k in _extra_fields(fs)},
        )

    def edge_kernel_args(self) -> tuple:
        """The fine pairwise data of :meth:`SegmentationProblem.edge_kernel_args`,
        gathered to this problem's edges (each coarse edge is one fine edge;
        ``ei, ej`` there are its fine faces)."""
        fe = self.fine_e
        (ei, ej, ti, tj, D, shell, eps, no_seam, weight, length, edge_vec, print_mode,
         prio) = self.fine.edge_kernel_args()
        return (ei[fe], ej[fe], ti[fe], tj[fe], D, shell, eps, no_seam, weight[fe] if len(weight) else weight,
                length[fe], edge_vec[fe], print_mode, prio)

    lookup = SegmentationProblem.lookup  # on the cluster-major label lists (marked: any face marked)

    def pairwise_hard(self, e: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return self.fine.pairwise_hard(self.fine_e[e], a, b)

    def seam_cost(self, e: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return self.fine.seam_cost(self.fine_e[e], a, b)

    def hard_weight(self, e: np.ndarray) -> np.ndarray:
        return self.fine.hard_weight(self.fine_e[e])

    def hard_score(self, labels: np.ndarray) -> int:
        return self.fine.hard_score(self.expand(labels))

    def energy(self, labels: np.ndarray) -> Energy:
        """Exact fine energy of the expanded labeling."""
        return self.fine.energy(labels[self.clusters.of_face])

    def expand(self, labels: np.ndarray) -> np.ndarray:
        """(m_fine,) int64 labels of the faces."""
        return labels[self.clusters.of_face]


def _extra_fields(fs: FaceSets) -> list[str]:
    import dataclasses

    base = {"label_directions", "direction_index", "sampled", "members_indptr", "members", "marked"}
    return [f.name for f in dataclasses.fields(fs) if f.name not in base]
