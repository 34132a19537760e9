"""API v1 in-process (no workers): uploads, refusals, idempotency, ETags, paging, auth, openapi.yaml."""

import base64
import json
import os

import pytest
import trimesh
from fastapi.testclient import TestClient
from helpers.bad_inputs import NAN_OBJ, NOT_A_MESH, TRUNCATED_STL, ply_tristrips, zip_bomb_3mf
from helpers.meshes import data_path

from app.api import create_app, write_openapi
from app.db import DatabaseUnavailable
from app.settings import Settings
from app.worker import Runtime, sign_webhook

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PROBLEM = "application/problem+json"


@pytest.fixture()
def svc(tmp_path):
    s = Settings(
        data_dir=str(tmp_path), max_upload_bytes=3_000_000, max_triangles=100_000, max_active_jobs=3, auth_cache_s=0
    )
    rt = Runtime(s)
    _, key_a = rt.store.create_key("a")
    _, key_b = rt.store.create_key("b")
    with TestClient(create_app(s, rt)) as c:
        c.headers["Authorization"] = f"Bearer {key_a}"
        yield c, rt, key_a, key_b


def _cube_stl() -> bytes:
    return trimesh.creation.box().export(file_type="stl")


def _upload(c, data: bytes, ctype="application/octet-stream"):
    return c.post("/v1/meshes", content=data, headers={"Content-Type": ctype})


def _is_problem(r, status):
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    body = r.json()
    assert body["status"] == status and body["title"] and body["detail"] and body["type"].startswith("https://")
    return body


def test_upload_raw_and_multipart(svc):
    c, rt, *_ = svc
    r = _upload(c, _cube_stl(), "model/stl")
    assert r.status_code == 201, r.text
    m = r.json()
    assert r.headers["location"] == f"/v1/meshes/{m['id']}"
    assert (m["format"], m["triangles"], m["bodies"], m["watertight"]) == ("stl", 12, 1, True)
    assert m["bounding_box"] == {"min": [-0.5, -0.5, -0.5], "max": [0.5, 0.5, 0.5]}
    # the format is sniffed from the bytes, not from the file name
    with open(data_path("spot.obj"), "rb") as fh:
        spot = fh.read()
    r2 = c.post("/v1/meshes", files={"file": ("spot.stl", spot, "model/stl")})
    assert r2.status_code == 201, r2.text
    assert r2.json()["format"] == "obj" and r2.json()["triangles"] == 5856 and r2.json()["bodies"] == 1
    assert c.get(f"/v1/meshes/{m['id']}").json()["sha256"] == m["sha256"]
    assert os.listdir(os.path.join(rt.settings.meshes_dir, "_incoming")) == []


@pytest.mark.parametrize(
    "data,status,needle",
    [
        (b"", 400, "empty"),
        (NOT_A_MESH, 415, "unknown mesh format"),
        (TRUNCATED_STL, 422, "truncated"),
        (ply_tristrips(), 422, "no triangles"),
        (NAN_OBJ, 422, "non-finite"),
        (zip_bomb_3mf(), 422, "entries"),
        (b"solid x\n" + b" " * 3_100_000, 413, "limit"),
        (trimesh.creation.icosphere(7).export(file_type="stl"), 413, "limit"),
    ],
    ids=["empty", "not-a-mesh", "truncated-stl", "tristrip-ply", "nan", "zip-bomb", "oversize-streamed", "oversize"],
)
def test_refused_uploads(svc, data, status, needle):
    c, rt, *_ = svc
    body = _is_problem(_upload(c, data), status)
    assert needle in body["detail"]
    assert os.listdir(os.path.join(rt.settings.meshes_dir, "_incoming")) == []


def test_triangle_cap_is_422(svc):
    c, *_ = svc
    small = Settings(data_dir=c.app.state.settings.data_dir, max_triangles=1000)
    with TestClient(create_app(small, Runtime(small))) as c2:
        c2.headers.update(c.headers)
        body = _is_problem(_upload(c2, trimesh.creation.icosphere(4).export(file_type="stl")), 422)  # 5120 triangles
    assert "more than the limit of 1000" in body["detail"]


def test_oversize_streamed_without_content_length(svc):
    c, rt, *_ = svc

    def gen():
        for _ in range(40):
            yield b"\0" * 100_000

    body = _is_problem(c.post("/v1/meshes", content=gen()), 413)
    assert "3000000" in body["detail"]
    assert os.listdir(os.path.join(rt.settings.meshes_dir, "_incoming")) == []


def test_auth_and_tenants(svc):
    c, rt, key_a, key_b = svc
    mid = _upload(c, _cube_stl()).json()["id"]
    job = c.post("/v1/jobs", json={"mesh_id": mid, "params": {"directions": 20}}).json()
    for hdr in ({}, {"Authorization": "Bearer nope"}, {"Authorization": "Basic abc"}):
        r = c.get(f"/v1/jobs/{job['id']}", headers=hdr) if hdr else TestClient(c.app).get(f"/v1/jobs/{job['id']}")
        _is_problem(r, 401)
        assert r.headers["www-authenticate"].startswith("Bearer")
    other = {"Authorization": f"Bearer {key_b}"}
    for method, url in (
        ("GET", f"/v1/jobs/{job['id']}"),
        ("POST", f"/v1/jobs/{job['id']}/cancel"),
        ("DELETE", f"/v1/jobs/{job['id']}"),
        ("GET", f"/v1/meshes/{mid}"),
    ):
        _is_problem(c.request(method, url, headers=other), 404)
    _is_problem(c.post("/v1/jobs", json={"mesh_id": mid}, headers=other), 404)
    assert c.get("/v1/jobs", headers=other).json()["items"] == []
    # a revoked key stops working
    kid = [k["id"] for k in rt.store.list_keys() if k["name"] == "b"][0]
    assert rt.store.revoke_key(kid)
    _is_problem(c.get("/v1/jobs", headers=other), 401)


def test_job_params_validated(svc):
    c, *_ = svc
    mid = _upload(c, _cube_stl()).json()["id"]
    body = _is_problem(c.post("/v1/jobs", json={"mesh_id": mid, "params": {"colour": "red"}}), 422)
    assert body["errors"][0]["loc"][-1] == "colour"
    body = _is_problem(c.post("/v1/jobs", json={"mesh_id": mid, "params": {"directions": 2}}), 422)
    assert "directions" in body["detail"]
    _is_problem(c.post("/v1/jobs", json={"mesh_id": mid, "bogus": 1}), 422)
    _is_problem(c.post("/v1/jobs", content=b"{not json", headers={"Content-Type": "application/json"}), 422)
    _is_problem(c.post("/v1/jobs", json={"mesh_id": "mesh_missing"}), 404)


def test_non_finite_and_out_of_scale_params_are_refused_before_storing(svc):
    """JSON's Infinity/NaN literals and lengths far beyond the mesh get a 422
    problem naming the field; no job is created."""
    c, *_ = svc
    mid = _upload(c, _cube_stl()).json()["id"]  # a unit cube: diagonal 1.73
    for params, field in (
        (b'{"wall_thickness": Infinity}', "wall_thickness"),
        (b'{"build_volume": [NaN, 1, 1]}', "build_volume"),
        (b'{"no_seam": [{"strokes": [{"points": [[NaN, 0, 0]], "radius": 1}]}]}', "no_seam"),
        (b'{"wall_thickness": 1e308}', "wall_thickness"),
        (b'{"max_deviation": 5.0}', "max_deviation"),
        (b'{"pour_direction": [0, 0, 0]}', "pour_direction"),
        (b'{"sprue_diameter": NaN}', "sprue_diameter"),
        (b'{"shrinkage": 50}', "shrinkage"),
    ):
        body = b'{"mesh_id": "' + mid.encode() + b'", "params": ' + params + b"}"
        r = c.post("/v1/jobs", content=body, headers={"Content-Type": "application/json"})
        problem = _is_problem(r, 422)
        assert field in problem["detail"], problem
    assert c.get("/v1/jobs").json()["items"] == []


def test_callback_to_an_internal_address_is_refused_at_creation(svc):
    c, *_ = svc
    mid = _upload(c, _cube_stl()).json()["id"]
    for url in ("http://127.0.0.1:5432/", "http://169.254.169.254/latest/meta-data", "http://[::1]:6379/"):
        problem = _is_problem(c.post("/v1/jobs", json={"mesh_id": mid, "callback_url": url}), 422)
        assert problem["errors"][0]["loc"] == ["callback_url"] and "internal" in problem["detail"]
    assert c.get("/v1/jobs").json()["items"] == []
    ok = c.post("/v1/jobs", json={"mesh_id": mid, "callback_url": "https://93.184.216.34/hook"})
    assert ok.status_code == 202, ok.text


def test_job_lifecycle_without_workers(svc):
    c, rt, *_ = svc
    mid = _upload(c, _cube_stl()).json()["id"]
    r = c.post("/v1/jobs", json={"mesh_id": mid, "params": {"directions": 20, "seed": 3}})
    assert r.status_code == 202 and r.headers["retry-after"] and r.headers["location"].startswith("/v1/jobs/job_")
    job = r.json()
    assert job["status"] == "queued" and job["params"]["seed"] == 3 and job["params"]["gamma"] == 0.05
    assert job["id"] in rt.pending_job_ids()
    g = c.get(job["links"]["self"])
    assert g.status_code == 200 and g.headers["etag"].startswith('"')
    assert c.get(job["links"]["self"], headers={"If-None-Match": g.headers["etag"]}).status_code == 304
    _is_problem(c.get(f"{job['links']['self']}/report"), 404)
    cz = c.post(job["links"]["cancel"])
    assert cz.status_code == 202 and cz.json()["status"] == "canceled"
    g2 = c.get(job["links"]["self"], headers={"If-None-Match": g.headers["etag"]})
    assert g2.status_code == 200 and g2.json()["status"] == "canceled"  # the ETag changed with the status
    _is_problem(c.post(job["links"]["cancel"]), 409)
    # a canceled job is never claimed by a worker
    assert rt.store.claim(job["id"], "w") is None
    assert c.delete(job["links"]["self"]).status_code == 204
    _is_problem(c.get(job["links"]["self"]), 404)


def test_idempotency_key(svc):
    c, *_ = svc
    mid = _upload(c, _cube_stl()).json()["id"]
    body = {"mesh_id": mid, "params": {"directions": 20}}
    h = {"Idempotency-Key": "order-42"}
    r1 = c.post("/v1/jobs", json=body, headers=h)
    r2 = c.post("/v1/jobs", json=body, headers=h)
    assert r1.status_code == r2.status_code == 202
    assert r1.json()["id"] == r2.json()["id"] and r2.headers["idempotent-replayed"] == "true"
    assert len(c.get("/v1/jobs").json()["items"]) == 1
    b = _is_problem(c.post("/v1/jobs", json={**body, "params": {"directions": 21}}, headers=h), 422)
    assert "Idempotency-Key" in b["detail"]


def test_active_job_limit_429(svc):
    c, *_ = svc
    mid = _upload(c, _cube_stl()).json()["id"]
    for _ in range(3):
        assert c.post("/v1/jobs", json={"mesh_id": mid}).status_code == 202
    r = c.post("/v1/jobs", json={"mesh_id": mid})
    _is_problem(r, 429)
    assert int(r.headers["retry-after"]) > 0


def _concurrently(n, fn):
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(n) as ex:
        return list(ex.map(fn, range(n)))


def test_limit_and_idempotency_hold_for_concurrent_requests(svc):
    c, rt, *_ = svc
    mid = _upload(c, _cube_stl()).json()["id"]
    codes = [r.status_code for r in _concurrently(12, lambda i: c.post("/v1/jobs", json={"mesh_id": mid}))]
    assert sorted(codes) == [202] * 3 + [429] * 9  # max_active_jobs is 3
    for j in c.get("/v1/jobs").json()["items"]:
        c.post(f"/v1/jobs/{j['id']}/cancel")
    h = {"Idempotency-Key": "walk-7"}
    rs = _concurrently(6, lambda i: c.post("/v1/jobs", json={"mesh_id": mid, "params": {"seed": 3}}, headers=h))
    assert {r.status_code for r in rs} == {202} and len({r.json()["id"] for r in rs}) == 1
    assert len(c.get("/v1/jobs", params={"status": "queued"}).json()["items"]) == 1
    assert len(rt.pending_job_ids() & {r.json()["id"] for r in rs}) == 1


def test_operator_limits_are_not_job_parameters(svc):
    c, *_ = svc
    mid = _upload(c, _cube_stl()).json()["id"]
    for params in ({"workers": 64}, {"max_triangles": 20_000_000}):
        b = _is_problem(c.post("/v1/jobs", json={"mesh_id": mid, "params": params}), 422)
        assert b["errors"][0]["loc"][-1] in params
    for name, value in (("directions", 5000), ("restarts", 64)):
        b = _is_problem(c.post("/v1/jobs", json={"mesh_id": mid, "params": {name: value}}), 422)
        assert "this service's limit" in b["detail"], b


def test_list_filter_and_cursor_pages(svc):
    c, rt, *_ = svc
    mid = _upload(c, _cube_stl()).json()["id"]
    ids = []
    for i in range(3):
        ids.append(c.post("/v1/jobs", json={"mesh_id": mid, "params": {"seed": i}}).json()["id"])
        c.post(f"/v1/jobs/{ids[-1]}/cancel")
    seen, cursor = [], None
    while True:
        page = c.get("/v1/jobs", params={"limit": 2, **({"cursor": cursor} if cursor else {})}).json()
        seen += [j["id"] for j in page["items"]]
        cursor = page["next_cursor"]
        if cursor is None:
            break
    assert seen == ids[::-1]  # newest first, each once
    assert [j["id"] for j in c.get("/v1/jobs", params={"status": "canceled"}).json()["items"]] == ids[::-1]
    assert c.get("/v1/jobs", params={"status": "running"}).json()["items"] == []
    _is_problem(c.get("/v1/jobs", params={"cursor": "garbage!"}), 400)
    _is_problem(c.get("/v1/jobs", params={"status": "sleeping"}), 422)


def test_multipart_job_in_one_call(svc):
    c, rt, *_ = svc
    r = c.post("/v1/jobs", files={"file": ("cube.stl", _cube_stl())}, data={"params": json.dumps({"directions": 30})})
    assert r.status_code == 202, r.text
    job = r.json()
    # the old name of the direction budget is still accepted
    assert job["params"]["direction_budget"] == 30 and c.get(f"/v1/meshes/{job['mesh_id']}").json()["triangles"] == 12
    b = _is_problem(c.post("/v1/jobs", files={"file": ("c.stl", _cube_stl())}, data={"params": '{"nope": 1}'}), 422)
    assert "nope" in b["detail"]


def test_bad_multipart_jobs_leave_nothing_behind(svc):
    c, rt, *_ = svc
    incoming = os.path.join(rt.settings.meshes_dir, "_incoming")
    for cb in ("http://127.0.0.1:9/hook", "http://", "https://ex.com/\r\nX-Evil: 1"):
        b = _is_problem(c.post("/v1/jobs", files={"file": ("c.stl", _cube_stl())}, data={"callback_url": cb}), 422)
        assert "callback_url" in b["detail"]
    many = {f"f{i}": "x" * 60_000 for i in range(20)}
    b = _is_problem(c.post("/v1/jobs", files={"file": ("c.stl", _cube_stl())}, data=many), 400)
    assert "unknown form field" in b["detail"]
    files = [("file", ("c.stl", _cube_stl()))] + [("params", (None, "{}"))] * 2
    _is_problem(c.post("/v1/jobs", files=files), 400)
    assert os.listdir(incoming) == [] and rt.store.mesh_bytes(rt.store.list_keys()[0]["id"]) == 0


def test_same_bytes_same_mesh_delete_and_quota(svc, tmp_path):
    c, rt, key_a, key_b = svc
    r1, r2 = _upload(c, _cube_stl()), _upload(c, _cube_stl())
    assert (r1.status_code, r2.status_code) == (201, 200) and r1.json()["id"] == r2.json()["id"]
    r3 = _upload(c, _cube_stl(), "model/stl")  # another key's upload of the same bytes is its own
    other = c.post("/v1/meshes", content=_cube_stl(), headers={"Authorization": f"Bearer {key_b}"})
    assert r3.json()["id"] == r1.json()["id"] and other.status_code == 201 and other.json()["id"] != r1.json()["id"]
    mid = r1.json()["id"]
    job = c.post("/v1/jobs", json={"mesh_id": mid}).json()
    _is_problem(c.delete(f"/v1/meshes/{mid}"), 409)  # a queued job uses it
    c.post(f"/v1/jobs/{job['id']}/cancel")
    assert c.delete(f"/v1/meshes/{mid}").status_code == 204
    _is_problem(c.get(f"/v1/meshes/{mid}"), 404)
    _is_problem(c.delete(f"/v1/meshes/{mid}"), 404)
    assert not os.path.exists(os.path.join(rt.settings.meshes_dir, mid))
    small = Settings(data_dir=str(tmp_path / "q"), max_mesh_bytes=1000, auth=False)
    with TestClient(create_app(small, Runtime(small))) as q:
        assert _upload(q, _cube_stl()).status_code == 201  # 684 bytes
        b = _is_problem(_upload(q, trimesh.creation.box((2, 1, 1)).export(file_type="stl")), 413)
        assert "quota" in b["detail"]


def test_security_headers_allow_and_quiet_readiness(svc, monkeypatch):
    c, rt, *_ = svc
    r = c.put("/v1/jobs/job_x")
    _is_problem(r, 405)
    assert r.headers["allow"] == "DELETE, GET"
    assert c.patch("/v1/jobs").headers["allow"] == "GET, POST"
    for path in ("/v1/jobs", "/healthz", "/viewer/", "/viewer/static/index.html", "/docs"):
        assert c.get(path).headers["x-content-type-options"] == "nosniff", path
    page, static = c.get("/viewer/"), c.get("/viewer/static/index.html")
    assert static.headers["content-security-policy"] == page.headers["content-security-policy"]
    assert "frame-ancestors 'none'" in static.headers["content-security-policy"]

    def down():
        raise DatabaseUnavailable('connection to server at "10.0.0.5", port 5432 failed: password for hc')

    monkeypatch.setattr(rt.store, "ping", down)
    r = c.get("/readyz")
    assert r.status_code == 503 and r.json()["checks"]["database"] == "unavailable" and "10.0.0.5" not in r.text


def test_openapi_references_all_resolve(tmp_path):
    doc = create_app(Settings(data_dir=str(tmp_path))).openapi()
    refs = set()

    def walk(x):
        if isinstance(x, dict):
            if isinstance(x.get("$ref"), str):
                refs.add(x["$ref"])
            for v in x.values():
                walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)

    walk(doc)
    names = set(doc["components"]["schemas"])
    assert "#/components/schemas/JobCreate" in refs
    assert {r for r in refs if r.removeprefix("#/components/schemas/") not in names} == set()


def test_sample_meshes_come_from_the_server(svc):
    c, *_ = svc
    assert "spot.obj" in c.get("/v1/samples").json()["items"]
    r = c.get("/v1/samples/spot.obj")
    with open(os.path.join(ROOT, "app", "data", "spot.obj"), "rb") as fh:
        assert r.status_code == 200 and r.content == fh.read()
    for name in ("nope.obj", "..%2F..%2Fpyproject.toml", "__init__.py"):
        _is_problem(c.get(f"/v1/samples/{name}"), 404)
    assert c.get("/v1/samples", headers={"Authorization": "Bearer hck_wrong"}).status_code == 401


def test_openapi_for_integrators(tmp_path, svc):
    """Bearer scheme (an Authorize button), operation ids = function names, a webhooks
    section, date-time formats, the report's schema, downloads without a JSON type."""
    doc = create_app(Settings(data_dir=str(tmp_path))).openapi()
    assert doc["components"]["securitySchemes"]["apiKey"] == {
        "type": "http", "scheme": "bearer", "bearerFormat": "hck_...", "description": doc["components"][
            "securitySchemes"]["apiKey"]["description"]}
    ops = {o["operationId"]: (p, m, o) for p, item in doc["paths"].items() for m, o in item.items()}
    names = {"upload_mesh", "create_job", "get_job", "list_jobs", "cancel_job", "get_artifact", "delete_mesh"}
    assert names <= set(ops)
    assert all(o.get("security") == [{"apiKey": []}] for name, (_, _, o) in ops.items()
               if name not in ("healthz", "readyz"))
    assert not any(p.get("name") == "authorization" for _, _, o in ops.values() for p in o.get("parameters", []))
    hook = doc["webhooks"]["jobFinished"]["post"]["requestBody"]["content"]["application/json"]["schema"]
    assert hook == {"$ref": "#/components/schemas/WebhookPayload"}
    job = doc["components"]["schemas"]["JobOut"]["properties"]
    assert job["created_at"]["format"] == "date-time"
    assert list(ops["get_artifact"][2]["responses"]["200"]["content"]) == ["application/octet-stream"]
    assert ops["get_report"][2]["responses"]["200"]["content"]["application/json"]["schema"] == {
        "$ref": "#/components/schemas/Report"}
    assert "examples" in doc["components"]["schemas"]["JobCreate"]
    c, *_ = svc
    page = c.get("/docs")
    assert page.status_code == 200 and "cdn" not in page.text and "jsdelivr" not in page.text
    for asset in ("swagger-ui-bundle.js", "swagger-ui.css"):
        assert c.get(f"/viewer/static/vendor/swagger-ui/{asset}").status_code == 200


def test_health(svc):
    c, *_ = svc
    assert c.get("/healthz").json()["status"] == "ok"
    r = c.get("/readyz").json()
    assert r["status"] == "ok" and r["checks"]["database"] == "ok"
    _is_problem(c.get("/v1/nothing-here"), 404)


def test_openapi_yaml_is_current(tmp_path):
    """openapi.yaml at the root is generated from the app: regenerate with `heightcut openapi --out openapi.yaml`."""
    text = write_openapi(create_app(Settings(data_dir=str(tmp_path))))
    with open(os.path.join(ROOT, "openapi.yaml")) as fh:
        assert fh.read() == text, "openapi.yaml is stale: run `heightcut openapi --out openapi.yaml`"


def test_webhook_signature_matches_standard_vector():
    h = sign_webhook(
        "whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw", "msg_p5jXN8AQM9LWM0D4loKWxJek", 1614265330, b'{"test": 2432232314}'
    )
    assert h["webhook-signature"] == "v1,g0hM9SsE+OTPJTGt/tmIKtSyZlE3uFJELVlNIOLJ1OE="
    assert h["webhook-id"] == "msg_p5jXN8AQM9LWM0D4loKWxJek" and h["webhook-timestamp"] == "1614265330"
    assert len(base64.b64decode(h["webhook-signature"][3:])) == 32


def test_constraint_params_and_from_job_validated_at_creation(svc):
    c, rt, *_ = svc
    mid = _upload(c, _cube_stl()).json()["id"]
    b = _is_problem(c.post("/v1/jobs", json={"mesh_id": mid, "params": {"no_seam": [{"faces": [0, 12]}]}}), 422)
    assert "out of range [0, 11]" in b["detail"] and b["errors"][0]["loc"][:2] == ["params", "no_seam"]
    _is_problem(
        c.post(
            "/v1/jobs", json={"mesh_id": mid, "params": {"no_deform": [{"strokes": [{"points": [], "radius": 1}]}]}}
        ),
        422,
    )
    ok = c.post("/v1/jobs", json={"mesh_id": mid, "params": {"no_seam": [{"name": "top", "faces": [0, 1]}]}})
    assert ok.status_code == 202 and ok.json()["params"]["no_seam"][0]["name"] == "top"
    _is_problem(c.post("/v1/jobs", json={"mesh_id": mid, "from_job": "job_nope"}), 404)
    b = _is_problem(c.post("/v1/jobs", json={"mesh_id": mid, "from_job": ok.json()["id"]}), 422)
    assert "succeeded" in b["detail"]
