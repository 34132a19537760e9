"""Refused inputs shared by the loader tests and the API tests."""

import io
import struct
import zipfile


def ply_tristrips() -> bytes:
    """A PLY whose faces are triangle strips (vertices, but no triangles)."""
    return (
        b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
        b"element tristrips 1\nproperty list int int vertex_indices\nend_header\n"
        b"0 0 0\n1 0 0\n0 1 0\n1 1 0\n4 0 1 2 3\n"
    )


def zip_bomb_3mf(entries: int = 10_001) -> bytes:
    """A 3MF (zip) with more entries than the reader accepts."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("3D/3dmodel.model", b"\0" * (1 << 20))
        for i in range(entries):
            z.writestr(f"x/{i}", b"")
    return buf.getvalue()


NAN_OBJ = b"v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n"
NOT_A_MESH = b"hello world, this is not a mesh\n" * 5
TRUNCATED_STL = b"\0" * 80 + struct.pack("<I", 10) + b"\0" * 100
