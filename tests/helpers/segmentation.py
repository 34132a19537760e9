"""Segmentation helpers shared by the segment tests."""

from __future__ import annotations

import numpy as np

from helpers.meshes import data_path
from pipeline.meshio import load_mesh
from segment.directions import DirectionOptions
from segment.energy import EnergyOptions, SegmentationProblem
from segment.expansion import ExpansionOptions
from segment.facesets import FaceSetOptions, compute_face_sets
from segment.geometry import connected_components, face_graph
from segment.segments import segment_mesh


def segment_with(V, F, budget=60, gamma=0.05, lam=1000.0, shell="eq4", restarts=2, seed=0, workers=1):
    fs = compute_face_sets(
        V, F, FaceSetOptions(gamma=gamma, sampling=DirectionOptions(budget=budget)), rng=np.random.default_rng(seed)
    )
    seg = segment_mesh(
        V,
        F,
        fs,
        EnergyOptions(label_cost=lam, shell=shell),
        ExpansionOptions(restarts=restarts, workers=workers, seed=seed),
    )
    return fs, seg


def spot_problem(budget, seed):
    """Spot's face sets for ``budget`` directions (seeded) and its segmentation problem."""

    m = load_mesh(data_path("spot.obj"))
    fs = compute_face_sets(
        m.V_unit, m.F, FaceSetOptions(sampling=DirectionOptions(budget=budget)), rng=np.random.default_rng(seed)
    )
    return fs, SegmentationProblem(m.V_unit, m.F, face_graph(m.F), fs, EnergyOptions())


def count_calls(monkeypatch, module, name):
    """Wrap ``<module>.<name>`` (where the optimizer looks it up) so that
    every call's result is appended to the returned list."""
    import importlib

    ex = importlib.import_module(module)
    calls = []
    fn = getattr(ex, name)

    def wrapper(*args):
        out = fn(*args)
        calls.append(out)
        return out

    monkeypatch.setattr(ex, name, wrapper)
    return calls


def no_memo(monkeypatch):
    """Make every optimizer state forget its rejected moves (each move is built)."""
    import segment.expansion as ex

    class NoMemo(dict):
        def get(self, key, default=None):
            return None

    init_state = ex.State.__init__

    def no_memo(self, *args):
        init_state(self, *args)
        self.rejected = NoMemo()

    monkeypatch.setattr(ex.State, "__init__", no_memo)


def assert_valid(F, fs, seg):
    g = face_graph(F)
    for s in range(seg.n_segments):
        faces = np.flatnonzero(seg.segment_of_face == s)
        keep = (seg.segment_of_face[g.dual_i] == s) & (seg.segment_of_face[g.dual_j] == s)
        n, lab = connected_components(len(F), g.dual_i[keep], g.dual_j[keep])
        assert len(np.unique(lab[faces])) == 1, f"segment {s} is not connected"
    for f in range(len(F)):
        assert np.isin(f, fs.faces_of(int(seg.labels[f])))
