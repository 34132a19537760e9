"""Upload parsing in a process of its own (app.parsing): limits that hold."""

import asyncio
import concurrent.futures as cf
import os
import subprocess
import sys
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
    assert "unused vertices" in r.json()["detail"]  # counted while streaming, never parsed
    assert time.perf_counter() - t < 60
    # and the next upload parses as usual
    ok = client.post("/v1/meshes", content=trimesh.creation.box().export(file_type="stl"))
    assert ok.status_code == 201, ok.text


def test_a_parse_over_its_memory_limit_fails_cleanly(tmp_path):
    settings = Settings(data_dir=str(tmp_path / "d"), auth=False, parse_memory_bytes=64 << 20)
    with TestClient(create_app(settings, Runtime(settings))) as c:
        r = c.post("/v1/meshes", content=trimesh.creation.icosphere(5).export(file_type="stl"))
        assert r.status_code == 422 and "memory" in r.json()["detail"], r.text


@pytest.mark.slow
def test_sequential_then_concurrent_uploads_never_hang(client):
    """What wedged the old pool: many uploads in a row, then several at once."""
    def box(i):  # other bytes each time (the same bytes would give the stored mesh)
        return trimesh.creation.box((1.0 + i, 1.0, 1.0)).export(file_type="stl")

    t = time.perf_counter()
    for i in range(45):  # what the old pool recycled at 50 tasks
        assert client.post("/v1/meshes", content=box(i)).status_code == 201
    with cf.ThreadPoolExecutor(10) as ex:
        codes = list(ex.map(lambda i: client.post("/v1/meshes", content=box(100 + i)).status_code, range(10)))
    assert codes == [201] * 10
    assert time.perf_counter() - t < 90


def _children(pid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    if int(fh.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(d))
            except (OSError, IndexError, ValueError):
                pass
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_parser_processes_die_with_a_killed_server(tmp_path):
    """The forkserver and its resource tracker do not outlive an API process killed with SIGKILL."""
    path = tmp_path / "cube.stl"
    trimesh.creation.box().export(path)
    script = tmp_path / "server.py"
    script.write_text(
        "import asyncio, sys, time\n"
        "from app.parsing import Parser\n"
        "if __name__ == '__main__':\n"
        f"    asyncio.run(Parser().parse({str(path)!r}, 1000))\n"
        "    print('ready', flush=True)\n"
        "    time.sleep(120)\n"
    )
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        kids = _children(proc.pid)
        assert len(kids) >= 1  # the forkserver (and the resource tracker)
    finally:
        proc.kill()
        proc.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.1)
    assert not any(_alive(k) for k in kids)
