"""Upload parsing in a process of its own (app.parsing): limits that hold."""

import asyncio
import concurrent.futures as cf
import time

import pytest
import trimesh
from fastapi.testclient import TestClient
from helpers.bad_inputs import vertex_bomb_3mf

from app.api import create_app
from app.parsing import ParseFailed, ParseLimits, Parser
from app.settings import Settings
from app.worker import Runtime

PROBLEM = "application/problem+json"


def test_a_parse_over_its_time_is_stopped(tmp_path):
    path = tmp_path / "cube.stl"
    trimesh.creation.box().export(path)
    fast = asyncio.run(Parser(ParseLimits(timeout_s=60)).parse(str(path), 1000))
    assert fast["triangles"] == 12
    with pytest.raises(ParseFailed, match="longer than"):
        asyncio.run(Parser(ParseLimits(timeout_s=1e-4)).parse(str(path), 1000))


@pytest.fixture
def client(tmp_path):
    settings = Settings(data_dir=str(tmp_path / "d"), auth=False, parse_memory_bytes=768 << 20)
    app = create_app(settings, Runtime(settings))
    with TestClient(app) as c:
        yield c


def test_decompression_bomb_is_refused_within_the_memory_limit(client):
    bomb = vertex_bomb_3mf()
    assert len(bomb) < 2_000_000
    t = time.perf_counter()
    r = client.post("/v1/meshes", content=bomb, headers={"Content-Type": "application/octet-stream"})
    assert r.status_code == 422 and r.headers["content-type"].startswith(PROBLEM), r.text
    assert "pars" in r.json()["detail"]  # the parser gave up within its address-space limit
    assert time.perf_counter() - t < 60
    # and the next upload parses as usual
    ok = client.post("/v1/meshes", content=trimesh.creation.box().export(file_type="stl"))
    assert ok.status_code == 201, ok.text


def test_sequential_then_concurrent_uploads_never_hang(client):
    """What wedged the old pool: many uploads in a row, then several at once."""
    cube = trimesh.creation.box().export(file_type="stl")
    for _ in range(12):
        assert client.post("/v1/meshes", content=cube).status_code == 201
    with cf.ThreadPoolExecutor(8) as ex:
        codes = list(ex.map(lambda _: client.post("/v1/meshes", content=cube).status_code, range(8)))
    assert codes == [201] * 8
