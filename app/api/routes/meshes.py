"""Mesh uploads and summaries."""

from __future__ import annotations

import os
import shutil

from fastapi import APIRouter, Depends, Request
from fastapi.responses import JSONResponse, Response

from app.api import crud
from app.api.deps import Parser, get_parser, get_settings, get_store, owner
from app.api.models import MeshOut, ProblemModel
from app.api.problems import ERR, NOT_FOUND, ApiError
from app.db import Store
from app.settings import Settings
from app.views import mesh_view

router = APIRouter(tags=["meshes"])

UPLOAD_BODY = {
    "requestBody": {
        "required": True,
        "description": (
            "The mesh file, as the raw body (any Content-Type, e.g. model/stl, application/octet-stream) "
            "or as multipart/form-data with a part named `file`. The format is sniffed from the bytes. "
            "At most HEIGHTCUT_MAX_UPLOAD_BYTES (default 200 MB), checked while streaming."
        ),
        "content": {
            "application/octet-stream": {"schema": {"type": "string", "format": "binary"}},
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "required": ["file"],
                    "additionalProperties": False,
                    "properties": {"file": {"type": "string", "format": "binary"}},
                }
            },
        },
    }
}


@router.post(
    "/v1/meshes",
    status_code=201,
    response_model=MeshOut,
    summary="Upload a mesh",
    description="201 with the new mesh; 200 with the mesh stored before when this key uploaded the same bytes.",
    openapi_extra=UPLOAD_BODY,
    responses={
        200: {"model": MeshOut, "description": "The same bytes were uploaded before: that mesh."},
        400: {"model": ProblemModel, "description": "Empty or malformed body."},
        413: {"model": ProblemModel, "description": "Larger than the upload limit or the key's storage quota."},
        415: {"model": ProblemModel, "description": "Not a known mesh format."},
        422: {"model": ProblemModel, "description": "Unparsable, no triangles, non-finite, over the triangle cap."},
        **ERR,
    },
)
async def upload_mesh(
    request: Request,
    who: str = Depends(owner),
    store: Store = Depends(get_store),
    settings: Settings = Depends(get_settings),
    parser: Parser = Depends(get_parser),
):
    up = await crud.receive_upload(request, settings)
    view, created = await crud.store_mesh(up, who, store, settings, parser)
    return JSONResponse(view, status_code=201 if created else 200, headers={"Location": f"/v1/meshes/{view['id']}"})


@router.get(
    "/v1/meshes/{mesh_id}", response_model=MeshOut, summary="A mesh's summary", responses={404: NOT_FOUND, **ERR}
)
def get_mesh(mesh_id: str, who: str = Depends(owner), store: Store = Depends(get_store)):
    row = store.get_mesh(who, mesh_id)
    if row is None:
        raise ApiError(404, "not-found", "Not found", f"no mesh {mesh_id}")
    return mesh_view(row)


@router.delete(
    "/v1/meshes/{mesh_id}",
    status_code=204,
    summary="Delete a mesh and its file",
    description="Frees the key's storage quota. Jobs that ran on it keep their results.",
    responses={404: NOT_FOUND, 409: {"model": ProblemModel, "description": "A queued or running job uses it."},
               **ERR},
)
def delete_mesh(mesh_id: str, who: str = Depends(owner), store: Store = Depends(get_store)):
    row = store.delete_mesh(who, mesh_id)
    if row is None:
        raise ApiError(404, "not-found", "Not found", f"no mesh {mesh_id}")
    if row == "in-use":
        raise ApiError(409, "in-use", "Mesh in use", f"a queued or running job uses mesh {mesh_id}; cancel it first")
    assert isinstance(row, dict)
    shutil.rmtree(os.path.dirname(row["path"]), ignore_errors=True)
    return Response(status_code=204)
