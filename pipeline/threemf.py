"""3MF packages written directly (3MF Core Specification 1.3, sections 3-4).

One model part (``3D/3dmodel.model``) with a mesh object per geometry and a
build item per placed instance, the package relationships and content types.
Coordinates are written with 9 significant digits, which round-trips the
float32 positions a slicer reads (and the pieces' files store); the text is
formatted in blocks while the previous block is compressed on a second
thread (zlib releases the GIL), at zlib level 1: the XML of a mesh is
repetitive, so the file is little larger than at the default level and
written several times faster.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

import numpy as np

#: 3MF's names of the input units (3MF Core Specification, model element).
UNIT_3MF = {"mm": "millimeter", "cm": "centimeter", "m": "meter", "in": "inch"}
#: Vertices or triangles formatted per block.
BLOCK = 32_768
#: zlib level of the package's parts.
COMPRESS_LEVEL = 1

_CORE_NS = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"
_RELS = ('<?xml version="1.0" encoding="UTF-8"?>\n'
         '<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">'
         '<Relationship Id="rel0" Target="/3D/3dmodel.model" '
         'Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/></Relationships>')
_TYPES = ('<?xml version="1.0" encoding="UTF-8"?>\n'
          '<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">'
          '<Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>'
          '<Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>'
          '</Types>')


@dataclass(frozen=True)
class Object3mf:
    """A mesh object of the model.

    Attributes
    ----------
    name : str
    V : (n, 3) float64
        Vertices, in the model's unit.
    F : (m, 3) int64
        Triangles, counter-clockwise seen from outside.
    """

    name: str
    V: np.ndarray
    F: np.ndarray


@dataclass(frozen=True)
class Item3mf:
    """A build item: object ``index`` placed by ``transform``.

    Attributes
    ----------
    index : int
        Index into the objects.
    name : str
        Its part number.
    transform : (4, 4) float64
        Affine placement (last row 0, 0, 0, 1).
    """

    index: int
    name: str
    transform: np.ndarray


def _mesh_xml(obj: Object3mf, oid: int) -> Iterator[str]:
    """The object element of ``obj``, in blocks of text."""
    yield f'<object id="{oid}" name={quoteattr(obj.name)} type="model"><mesh><vertices>'
    V = np.asarray(obj.V, dtype=np.float64)
    for i in range(0, len(V), BLOCK):
        b = V[i:i + BLOCK]
        yield ('<vertex x="%.9g" y="%.9g" z="%.9g"/>' * len(b)) % tuple(b.ravel().tolist())
    yield "</vertices><triangles>"
    F = np.asarray(obj.F, dtype=np.int64)
    for i in range(0, len(F), BLOCK):
        t = F[i:i + BLOCK]
        yield ('<triangle v1="%d" v2="%d" v3="%d"/>' * len(t)) % tuple(t.ravel().tolist())
    yield "</triangles></mesh></object>"


def _model_xml(objects: Sequence[Object3mf], items: Sequence[Item3mf], unit: str) -> Iterator[str]:
    yield (f'<?xml version="1.0" encoding="UTF-8"?>\n<model unit="{UNIT_3MF[unit]}" xml:lang="en-US" '
           f'xmlns="{_CORE_NS}"><resources>')
    for k, obj in enumerate(objects):
        yield from _mesh_xml(obj, k + 1)
    yield "</resources><build>"
    for it in items:
        m = np.asarray(it.transform, dtype=np.float64)[:3, :4].T.ravel()  # 3MF: rows of the 4x3 transposed
        yield (f'<item objectid="{it.index + 1}" partnumber={quoteattr(it.name)} transform="'
               + " ".join(f"{x:.17g}" for x in m.tolist()) + '"/>')
    yield "</build></model>"


def write_3mf(path: str, objects: Sequence[Object3mf], items: Sequence[Item3mf], unit: str) -> None:
    """Write a 3MF package atomically (a temporary file renamed over ``path``).

    Parameters
    ----------
    path : str
    objects : sequence of Object3mf
    items : sequence of Item3mf
        What the build places, each referring to one of ``objects``.
    unit : {"mm", "cm", "m", "in"}
        The model's unit, so that a slicer reads the coordinates at their true size.
    """
    if unit not in UNIT_3MF:
        raise ValueError(f"unit: expected one of {sorted(UNIT_3MF)}, got {unit!r}")
    if any(not 0 <= it.index < len(objects) for it in items):
        raise ValueError(f"items: expected object indices in [0, {len(objects)}), got "
                         f"{[it.index for it in items]}")
    tmp = f"{path}.tmp"
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED, compresslevel=COMPRESS_LEVEL) as z:
        z.writestr("[Content_Types].xml", _TYPES)
        z.writestr("_rels/.rels", _RELS)
        with z.open("3D/3dmodel.model", "w", force_zip64=True) as fh, ThreadPoolExecutor(1) as ex:
            pending: Future | None = None
            for text in _model_xml(objects, items, unit):
                data = text.encode()
                if pending is not None:
                    pending.result()
                pending = ex.submit(fh.write, data)
            if pending is not None:
                pending.result()
    os.replace(tmp, path)
