"""Flanges and registration keys: contacts and keys on hand-made boxes, and a
sphere's two-piece mold checked from the written pieces."""

import json

import numpy as np
import pytest
import trimesh
from helpers.meshes import written_pieces

from deform.deviation import distances_to_surface
from mold.keys import KeyOptions, contact, key_at, key_solids
from mold.pieces import Solid, to_manifold
from pipeline.meshio import clean_mesh
from pipeline.params import JobParams
from pipeline.run import run_pipeline


def _box(lo, hi) -> Solid:
    b = trimesh.creation.box(bounds=[lo, hi])
    return Solid(np.asarray(b.vertices, dtype=np.float64), np.asarray(b.faces, dtype=np.int64))


def test_two_boxes_touch_along_their_shared_face():
    """[0,1]^3 beside [1,2]x[0,1]^2: the contact is the first box's +x face
    (its two triangles), with the normal +x; a box 0.1 away touches nothing."""
    a, b = _box([0, 0, 0], [1, 1, 1]), _box([1, 0, 0], [2, 1, 1])
    C, N = contact(a, to_manifold(b, precise=True), 1e-6)
    assert len(C) == 2 and np.allclose(C[:, 0], 1.0) and np.allclose(N, [1.0, 0.0, 0.0])
    C, _ = contact(a, to_manifold(_box([1.1, 0, 0], [2, 1, 1]), precise=True), 1e-6)
    assert len(C) == 0


def _stacked():
    """Two 20 mm blocks, f on top of g, and a far-away cast."""
    f, g = _box([0, 0, 10], [20, 20, 20]), _box([0, 0, 0], [20, 20, 10])
    return f, g, to_manifold(_box([100, 100, 100], [101, 101, 101]), precise=True)


def test_a_key_crosses_the_contact_along_the_first_pieces_direction():
    """f leaves along +z: the pin stands on g along +z, half in each block, and
    its socket is the clearance wider; sliding f along the contact gets no key."""
    f, g, cast = _stacked()
    held = (to_manifold(f, precise=True), to_manifold(g, precise=True))
    up = np.array([0.0, 0.0, 1.0])
    key = key_at(np.array([10.0, 10.0, 10.0]), -up, up, 0, 1, held, cast, KeyOptions(4.0, 0.2), 1e-9)
    assert key is not None and key.pin_piece == 1 and key.socket_piece == 0
    assert np.allclose(key.axis, up) and key.start[2] < 10.0 < key.start[2] + key.length
    assert key.start[2] + key.length / 2 == pytest.approx(10.0)
    pin, socket = key_solids(key)
    assert (pin ^ held[0]).volume() == pytest.approx((pin ^ held[1]).volume(), rel=1e-6)
    # the socket is a prism 0.2 wider all round and 0.2 deeper
    r, cl, L = key.radius, key.clearance, key.length
    area = lambda rad: 0.5 * 24 * rad**2 * np.sin(2 * np.pi / 24)  # noqa: E731
    assert socket.volume() == pytest.approx(area(r + cl) * (L + cl), rel=1e-9)
    sideways = np.array([1.0, 0.0, 0.0])
    assert key_at(np.array([10.0, 10.0, 10.0]), -up, sideways, 0, 1, held, cast, KeyOptions(4.0, 0.2), 1e-9) is None
    # a pin that would stick out of the blocks is refused
    assert key_at(np.array([0.5, 10.0, 10.0]), -up, up, 0, 1, held, cast, KeyOptions(4.0, 0.2), 1e-9) is None


def _circle(start, axis, t, radius, n=48):
    """Points on the circle of ``radius`` about the axis at ``t`` along it."""
    side = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    side /= np.linalg.norm(side)
    up = np.cross(axis, side)
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return start + t * axis + radius * (np.cos(a)[:, None] * side + np.sin(a)[:, None] * up)


@pytest.fixture(scope="module")
def sphere_mold(tmp_path_factory):
    m = trimesh.creation.icosphere(3, radius=20.0)
    mesh = clean_mesh(np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64))
    out = tmp_path_factory.mktemp("sphere") / "out"
    run_pipeline(mesh, JobParams(), str(out))
    return out, json.loads((out / "report.json").read_text())


def test_the_sphere_mold_gets_flanges_bolts_and_keys_and_still_comes_apart(sphere_mold):
    """Two pieces with opposite directions: at least two flanges, each with a
    bolt hole, and two keys; from the written pieces every pin is on its piece,
    clear of the other, with the clearance all round (to 10%); the bolt holes
    go through; the verdict, which re-tests removal, passes."""
    out, rep = sphere_mold
    assert rep["verdict"]["manufacturable"] is True, rep["verdict"]["reasons"]
    assert rep["mold"]["all_removable"] is True
    fs = rep["fasteners"]
    assert fs["made"] and fs["clamping"] == "flanges"
    (pair,) = fs["pairs"]
    assert pair["flanges"] >= 2 and pair["bolts"] >= 2 and pair["keys"] >= 2 and pair["reason"] is None
    solids = written_pieces(out)
    man = [to_manifold(s, precise=True) for s in solids]
    for k in fs["keys"]:
        start, axis = np.asarray(k["start"]), np.asarray(k["axis"])
        r, cl, L = k["diameter"] / 2, k["clearance"], k["length"]
        assert cl == pytest.approx(0.2)
        pin = trimesh.creation.cylinder(radius=0.98 * r, segment=[start, start + axis * L], sections=24)
        pin_m = to_manifold(Solid(np.asarray(pin.vertices), np.asarray(pin.faces, dtype=np.int64)), precise=True)
        assert (pin_m - man[k["pin_piece"]]).volume() < 1e-6 * pin_m.volume()
        assert (pin_m ^ man[k["socket_piece"]]).volume() < 1e-6 * pin_m.volume()
        sock = solids[k["socket_piece"]]
        gap = distances_to_surface(_circle(start, axis, 0.75 * L, r), sock.V, sock.F)
        assert gap.min() > 0.9 * cl and gap.max() < 1.1 * cl
        # f comes out first: its direction is the pin's axis
        order = {p["piece"]: p["order"] for p in rep["mold"]["pieces"]}
        assert order[k["socket_piece"]] < order[k["pin_piece"]]
    for f in fs["flanges"]:
        c, n = np.asarray(f["bolt_hole"]), np.asarray(f["normal"])
        for m_ in man:
            assert not m_.ray_cast(c - 30 * n, c + 30 * n)
    feats = {p["piece"]: {x["kind"] for x in p["features"]} for p in rep["mold"]["pieces"]}
    assert {"flange", "pin"} <= feats[fs["keys"][0]["pin_piece"]]
    assert {"flange", "socket"} <= feats[fs["keys"][0]["socket_piece"]]


def test_keys_only_report_the_walls_too_narrow(tmp_path):
    """Without flanges the sphere's pieces touch only along their contact
    walls, narrower than a 4 mm pin: no key, and the pair says why."""
    m = trimesh.creation.icosphere(3, radius=20.0)
    mesh = clean_mesh(np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64))
    out = tmp_path / "out"
    run_pipeline(mesh, JobParams(flanges=False, channels=False), str(out))
    rep = json.loads((out / "report.json").read_text())
    (pair,) = rep["fasteners"]["pairs"]
    assert pair["flanges"] == 0 and pair["keys"] == 0 and pair["reason"]
    assert rep["verdict"]["manufacturable"] is True


def test_a_clearance_of_half_the_pin_is_refused():
    with pytest.raises(ValueError, match="key_clearance"):
        JobParams(key_diameter=2.0, key_clearance=1.0)


def test_a_flat_torus_gets_flanges_around_its_rim(tmp_path):
    """80 x 80 x 20 mm: only 20 mm high, yet its two pieces meet along a rim
    of 250 mm; the 16 mm lugs fit there, bolted, and the mold still passes."""
    m = trimesh.creation.torus(major_radius=30.0, minor_radius=10.0, major_sections=64, minor_sections=24)
    mesh = clean_mesh(np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64))
    rep = run_pipeline(mesh, JobParams(), str(tmp_path / "out")).report
    fs = rep["fasteners"]
    assert fs["made"], fs
    assert sum(f["bolt_hole"] is not None for f in fs["flanges"]) >= 2
    assert rep["verdict"]["manufacturable"] is True, rep["verdict"]["reasons"]


def test_a_part_that_opens_the_cavity_is_found_and_left_out():
    """Two 4 mm half-boxes around a 2 mm cube seal its cavity. A bolt hole
    drilled down through the upper half into the cavity opens it, one drilled
    beside the cube does not; only the first is left out, and the second is
    still applied after it."""
    from mold.flanges import _leaking, _Parts
    from mold.keys import cylinder
    from mold.molds import one_mold

    cube = _box([-1, -1, -1], [1, 1, 1])
    cm = to_manifold(cube, precise=True)
    man = [to_manifold(_box([-2, -2, 0], [2, 2, 2]), precise=True) - cm,
           to_manifold(_box([-2, -2, -2], [2, 2, 0]), precise=True) - cm]
    groups, casts = one_mold(len(cube.F), 2), [(cm, cube)]
    into = _Parts((0, 1), None, None, cylinder(np.array([0.0, 0, 3]), np.array([0.0, 0, -1]), 2.5, 0.3), None,
                  ("into",))
    beside = _Parts((0, 1), None, None, cylinder(np.array([1.6, 1.6, 3]), np.array([0.0, 0, -1]), 6.0, 0.2), None,
                    ("beside",))
    drilled = [m - into.hole - beside.hole for m in man]
    assert _leaking(man, drilled, [into, beside], casts, groups, [True]) == {("into",)}
    ok = [m - beside.hole for m in man]
    assert _leaking(man, ok, [into, beside], casts, groups, [True]) == set()  # the flanged pieces seal it
    assert _leaking(man, drilled, [into, beside], casts, groups, [False]) == set()  # never sealed: nothing to keep
    # a channel drilled into the cavity leaks by design; its plug seals it again,
    # and with the plug the part that opens the cavity is still the one found
    from mold.flanges import _sealed

    channel = cylinder(np.array([0.5, 0.5, 3]), np.array([0.0, 0, -1]), 2.5, 0.2)
    plug = channel - cm
    piped = [m - channel for m in man]
    assert not _sealed(piped, cube, 1) and _sealed(piped + [plug], cube, 1)
    assert _leaking(piped, [m - into.hole - beside.hole for m in piped], [into, beside], casts, groups, [True],
                    [[plug]]) == {("into",)}
