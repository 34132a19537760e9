"""Build FaceSets by hand for small synthetic problems."""

import numpy as np

from segment.facesets import FaceSets


def make_facesets(directions, member_lists, marked_lists=None, n_faces=None):
    D = np.asarray(directions, dtype=float)
    D = D / np.linalg.norm(D, axis=1, keepdims=True)
    members = [np.sort(np.asarray(m, dtype=np.int64)) for m in member_lists]
    if marked_lists is None:
        marked = [np.zeros(len(m), bool) for m in members]
    else:
        marked = [np.isin(m, mk) for m, mk in zip(members, marked_lists, strict=False)]
    indptr = np.zeros(len(members) + 1, dtype=np.int64)
    np.cumsum([len(m) for m in members], out=indptr[1:])
    return FaceSets(
        label_directions=D,
        direction_index=np.arange(len(D)),
        sampled=D,
        members_indptr=indptr,
        members=np.concatenate(members),
        marked=np.concatenate(marked),
        flipped=np.zeros(indptr[-1], bool),
        area=np.array([len(m) for m in members], dtype=float),
        timings_s={},
    )
