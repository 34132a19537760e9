"""Separate molds for separate bodies (mold.molds): two spheres stacked so close
that each one's pieces reach into the other are two molds that each come apart;
bodies whose boxes intersect stay one mold, and then the same pieces fail."""

import numpy as np
import trimesh
from helpers.molds import stacked_spheres

from mold.assembly import AssemblyOptions, build_assembly
from mold.certify import certify
from mold.molds import mold_groups


def test_bodies_with_disjoint_boxes_are_separate_molds():
    V, F, seg, D = stacked_spheres(2.6)
    g = mold_groups(V, F, seg, 4)
    assert g.count == 2
    assert g.segment.tolist() == [0, 0, 1, 1]
    assert g.bodies.tolist() == [1, 1]
    assert (g.face[: len(F) // 2] == 0).all() and (g.face[len(F) // 2:] == 1).all()


def test_nested_and_intersecting_boxes_share_a_mold():
    inner = trimesh.creation.icosphere(2, radius=0.5)
    outer = trimesh.creation.icosphere(2, radius=2.0)
    V = np.concatenate([outer.vertices, inner.vertices])
    F = np.concatenate([outer.faces, inner.faces[:, ::-1] + len(outer.vertices)]).astype(np.int64)
    g = mold_groups(V, F, np.zeros(len(F), dtype=np.int64), 1)
    assert g.count == 1 and g.bodies.tolist() == [2]
    V, F, seg, D = stacked_spheres(1.9)  # boxes overlap by 0.1 along z
    assert mold_groups(V, F, seg, 4).count == 1


def test_each_body_gets_a_mold_that_comes_apart():
    # the upper piece of the lower sphere reaches 1 + wall = 2 above its centre,
    # into the upper sphere (from 1.6): as one mold it could not be made
    V, F, seg, D = stacked_spheres(2.6)
    asm = build_assembly(V, F, seg, D, AssemblyOptions("mold", wall=1.0), cast_closed=True)
    assert asm.groups is not None and asm.groups.count == 2
    v = certify(V, F, V, F, seg, D, asm.solids, "mold", 0.01, cast_closed=True)
    assert v.manufacturable, [r.detail for r in v.reasons]
    pieces = v.measured["pieces"]
    assert pieces["molds"] == 2
    assert sorted(pieces["removal"]["order"]) == [0, 1, 2, 3]
    assert pieces["cavity"]["relative_difference"] < 1e-4
    assert len(pieces["cavity"]["molds"]) == 2


def test_the_same_pieces_as_one_mold_fail():
    # shifted sideways, the spheres apart but their boxes overlapping: one mold, and the
    # lower sphere's upper piece runs into the upper sphere and its lower piece
    V, F, seg, D = stacked_spheres(1.95, shift_x=1.0)  # centres 2.19 apart: no contact
    asm = build_assembly(V, F, seg, D, AssemblyOptions("mold", wall=1.0), cast_closed=True)
    assert asm.groups is not None and asm.groups.count == 1
    v = certify(V, F, V, F, seg, D, asm.solids, "mold", 0.01, cast_closed=True)
    assert not v.manufacturable
    assert {r.check for r in v.reasons} & {"overlap", "cast_overlap", "removal"}
