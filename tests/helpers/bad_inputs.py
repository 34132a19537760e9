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


def vertex_bomb_3mf(n_vertices: int = 2_000_000) -> bytes:
    """A 3MF of one triangle plus ``n_vertices`` unused vertices: a few hundred KB
    zipped, over a hundred MB inflated, gigabytes to parse."""
    head = (b'<?xml version="1.0" encoding="UTF-8"?><model unit="millimeter" '
            b'xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02"><resources>'
            b'<object id="1" type="model"><mesh><vertices>')
    tail = (b'</vertices><triangles><triangle v1="0" v2="1" v3="2"/></triangles></mesh></object>'
            b'</resources><build><item objectid="1"/></build></model>')
    body = b'<vertex x="0" y="0" z="0"/><vertex x="1" y="0" z="0"/><vertex x="0" y="1" z="0"/>'
    body += b'<vertex x="1.5" y="2.5" z="3.5"/>' * n_vertices
    rels = (b'<?xml version="1.0" encoding="UTF-8"?><Relationships '
            b'xmlns="http://schemas.openxmlformats.org/package/2006/relationships">'
            b'<Relationship Target="/3D/3dmodel.model" Id="rel0" Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/></Relationships>')
    types = (b'<?xml version="1.0" encoding="UTF-8"?><Types xmlns="http://schemas.openxmlformats.org/package/2006/'
             b'content-types"><Default Extension="rels" ContentType="application/vnd.openxmlformats-package.'
             b'relationships+xml"/><Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-'
             b'3dmodel+xml"/></Types>')
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("3D/3dmodel.model", head + body + tail)
        z.writestr("_rels/.rels", rels)
        z.writestr("[Content_Types].xml", types)
    return buf.getvalue()
