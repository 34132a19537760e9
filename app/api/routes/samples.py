"""Sample meshes shipped with the service, so a walkthrough needs no file of its own."""

from __future__ import annotations

import os
from importlib import resources

from fastapi import APIRouter, Depends
from fastapi.responses import FileResponse

from app.api.deps import owner
from app.api.problems import ERR, NOT_FOUND, ApiError

router = APIRouter(tags=["meshes"])


def _samples() -> dict[str, str]:
    root = str(resources.files("app") / "data")
    return {f: os.path.join(root, f) for f in sorted(os.listdir(root)) if f.endswith((".obj", ".stl", ".ply"))}


@router.get("/v1/samples", summary="Names of the sample meshes", responses={**ERR})
def list_samples(who: str = Depends(owner)) -> dict[str, list[str]]:
    return {"items": list(_samples())}


@router.get(
    "/v1/samples/{name}",
    summary="Download a sample mesh",
    response_class=FileResponse,
    responses={200: {"content": {"model/obj": {"schema": {"type": "string", "format": "binary"}}}},
               404: NOT_FOUND, **ERR},
)
def get_sample(name: str, who: str = Depends(owner)):
    path = _samples().get(name)
    if path is None:
        raise ApiError(404, "not-found", "Not found", f"no sample {name}; GET /v1/samples lists them")
    return FileResponse(path, media_type="model/obj" if name.endswith(".obj") else "application/octet-stream",
                        filename=name)
