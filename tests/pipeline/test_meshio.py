
import numpy as np
import pytest
import trimesh
from helpers.bad_inputs import NAN_OBJ, NOT_A_MESH, TRUNCATED_STL, ply_tristrips, zip_bomb_3mf
from helpers.meshes import data_path

from pipeline.meshio import MeshError, clean_mesh, load_mesh, sniff_format


def test_spot_one_watertight_body():
    m = load_mesh(data_path("spot.obj"))
    assert m.bodies == 1 and m.watertight and len(m.F) == 5856


def test_spot_with_split_uv_vertices_merges():
    # rebuild spot as a triangle soup (every face with its own vertices, as UV seams do)
    m = load_mesh(data_path("spot.obj"))
    V = m.V[m.F].reshape(-1, 3)
    F = np.arange(len(V)).reshape(-1, 3)
    c = clean_mesh(V, F)
    assert c.bodies == 1 and c.watertight and len(c.F) == 5856 and c.merged_vertices > 0


def test_bunny_open_with_holes():
    m = load_mesh(data_path("stanford-bunny.obj"))
    assert m.bodies == 1 and not m.watertight and len(m.F) == 69451


def test_outward_orientation_and_units():
    box = trimesh.creation.box((10, 20, 30))
    F = np.asarray(box.faces)[:, ::-1].copy()  # inside-out
    F[:3] = F[:3][:, ::-1]  # and inconsistent
    data = trimesh.Trimesh(box.vertices, F, process=False).export(file_type="stl")
    m = load_mesh(data)
    tm = trimesh.Trimesh(m.V, m.F, process=False)
    assert tm.is_winding_consistent and tm.volume == pytest.approx(6000.0)
    np.testing.assert_allclose(m.V.max(0) - m.V.min(0), [10, 20, 30])  # input units kept
    np.testing.assert_allclose(m.V_unit.max(0), [1 / 3, 2 / 3, 1.0])
    np.testing.assert_allclose(m.to_input(m.V_unit), m.V)


def test_two_bodies_degenerate_and_duplicate_faces():
    a = trimesh.creation.icosphere(1)
    b = trimesh.creation.icosphere(1)
    b.apply_translation((5, 0, 0))
    V = np.concatenate([a.vertices, b.vertices])
    F = np.concatenate([a.faces, b.faces + len(a.vertices)])
    F = np.concatenate([F, F[:2], [[0, 0, 1]], [[0, 1, 1]]])
    c = clean_mesh(V, F)
    assert c.bodies == 2 and c.watertight
    assert c.dropped_duplicate == 2 and c.dropped_degenerate == 2


@pytest.mark.parametrize("fmt", ["stl", "obj", "ply", "off", "glb", "3mf"])
def test_formats_roundtrip(fmt):
    box = trimesh.creation.box((1, 2, 3))
    data = box.export(file_type=fmt)
    if isinstance(data, str):
        data = data.encode()
    assert sniff_format(data) == fmt
    m = load_mesh(data)
    assert len(m.F) == 12 and m.watertight


def test_ascii_stl():
    data = trimesh.creation.box().export(file_type="stl_ascii").encode()
    assert sniff_format(data) == "stl"
    assert len(load_mesh(data).F) == 12


@pytest.mark.parametrize(
    "data,msg",
    [
        (b"", "empty"),
        (NOT_A_MESH, "unknown mesh format"),
        (ply_tristrips(), "no triangles"),
        (NAN_OBJ, "non-finite"),
        (TRUNCATED_STL, "truncated"),
    ],
)
def test_refused_inputs(data, msg):
    with pytest.raises(MeshError, match=msg):
        load_mesh(data)


def test_triangle_cap():
    data = trimesh.creation.icosphere(2).export(file_type="stl")
    with pytest.raises(MeshError, match="more than the limit of 100"):
        load_mesh(data, max_triangles=100)


def test_zip_bomb_3mf_refused():
    with pytest.raises(MeshError, match="entries"):
        load_mesh(zip_bomb_3mf())


@pytest.mark.slow  # 6-8 s
def test_3mf_elements_are_counted_while_streaming(tmp_path):
    """A 3MF that inflates to 130 MB of unused vertices is refused by counting its
    elements chunk by chunk: the parse stays far below 500 MB and takes seconds."""
    import subprocess
    import sys

    from helpers.bad_inputs import vertex_bomb_3mf

    bomb = tmp_path / "bomb.3mf"
    bomb.write_bytes(vertex_bomb_3mf(4_000_000))
    # peak RSS of the parsing process: VmHWM (ru_maxrss would carry the forking test process's peak over exec)
    code = ("import sys\nfrom pipeline.meshio import MeshError, load_mesh\n"
            "try:\n    load_mesh(sys.argv[1], max_triangles=int(sys.argv[2]))\n"
            "except MeshError as exc:\n    print(exc)\n"
            "hwm = [ln for ln in open('/proc/self/status') if ln.startswith('VmHWM')][0]\n"
            "print(int(hwm.split()[1]) // 1024)\n")
    for cap, needle in ((2_000_000, "unused vertices"), (1_000_000, "more than 3000000 vertices")):
        out = subprocess.run([sys.executable, "-c", code, str(bomb), str(cap)], capture_output=True, text=True,
                             check=True, timeout=120).stdout.splitlines()
        assert needle in out[0], out
        assert int(out[-1]) < 500, f"peak RSS {out[-1]} MB"
    # a legitimate 3MF still loads, with the same triangles
    spot = trimesh.load(data_path("spot.obj"), process=False)
    assert len(load_mesh(spot.export(file_type="3mf")).F) == 5856
