"""The browser viewer in headless Chromium (Debian's chromium, driven by Playwright)
against a live ``heightcut serve``.

One finished job on spot: the page asks for the key, loads with no console
errors, shows exactly one colour per segment (unshaded, read back from
screenshots from six sides), toggles the deformed surface with its deviation
legend, explodes the pieces along their directions; then a no-seam stroke
painted with the mouse across a seam becomes a new job (progress on the page)
whose result has no seam edge touching the stroke.

Screenshots of every view go to ``$HEIGHTCUT_ARTIFACTS/viewer`` (default
``test-artifacts/viewer`` in the checkout).
"""

import io
import os
import shutil

import httpx
import numpy as np
import pytest
from helpers.live_server import LiveServer, wait_for
from helpers.meshes import data_path

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
REQUIRED = os.environ.get("HEIGHTCUT_REQUIRE_BROWSER") == "1"
ARTIFACTS = os.environ.get(
    "HEIGHTCUT_ARTIFACTS",
    os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "test-artifacts"),
)
SMALL = {"directions": 16, "restarts": 1, "arap_iterations": 5}
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
]

pytestmark = pytest.mark.slow


def _browser_or_skip():
    try:
        from playwright.sync_api import sync_playwright  # noqa: F401
    except ImportError:
        if REQUIRED:
            raise
        pytest.skip("playwright is not installed")
    if not os.path.exists(CHROMIUM):
        if REQUIRED:
            raise AssertionError(f"HEIGHTCUT_REQUIRE_BROWSER=1 but {CHROMIUM} is missing")
        pytest.skip("Debian's chromium is not installed")


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    _browser_or_skip()
    root = tmp_path_factory.mktemp("viewer")
    srv = LiveServer(str(root / "data"), workers=1)
    os.makedirs(srv.data_dir, exist_ok=True)
    key = srv.create_key()
    srv.start()
    client = httpx.Client(base_url=srv.url, headers={"Authorization": f"Bearer {key}"}, timeout=60)
    with open(data_path("spot.obj"), "rb") as fh:
        mesh = client.post("/v1/meshes", content=fh.read(), headers={"Content-Type": "application/octet-stream"}).json()
    r = client.post("/v1/jobs", json={"mesh_id": mesh["id"], "params": SMALL})
    assert r.status_code == 202, r.text
    job = wait_for(client, r.json()["id"], timeout=240)
    assert job["status"] == "succeeded", job["error"]
    yield srv, client, key, job
    client.close()
    srv.stop()


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


def _shots():
    d = os.path.join(ARTIFACTS, "viewer")
    os.makedirs(d, exist_ok=True)
    return d


def _open(browser, live, job_id):
    srv, _client, key, _job = live
    # bypass_csp: Playwright's wait_for_function evaluates strings, which the page's CSP forbids
    page = browser.new_page(viewport={"width": 1280, "height": 800}, bypass_csp=True)
    errors = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(f"{srv.url}/viewer/jobs/{job_id}")
    page.wait_for_selector("#key-dialog[open]", timeout=20_000)  # asks for the key before any API call
    page.fill("#key-input", key)
    page.click("#key-form button")
    page.wait_for_function("document.body.dataset.state !== 'loading'", timeout=90_000)
    assert page.evaluate("document.body.dataset.state") == "ready", page.inner_text("#error")
    return page, errors


#: JS: whether the element with this id lies in the visible part of every scrolling ancestor and the window.
IN_VIEW = """(id) => {
  const el = document.getElementById(id); const r = el.getBoundingClientRect();
  for (let p = el.parentElement; p; p = p.parentElement) {
    if (/(auto|scroll)/.test(getComputedStyle(p).overflowY)) {
      const q = p.getBoundingClientRect(); if (r.bottom <= q.top || r.top >= q.bottom) return false;
    }
  }
  return r.bottom > 0 && r.top < innerHeight;
}"""


def _pixels(page) -> np.ndarray:
    from PIL import Image

    box = page.locator("#view canvas").bounding_box()
    png = page.screenshot(clip=box)
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int32)


def _labels(client, job_id):
    import trimesh

    lab = client.get(f"/v1/jobs/{job_id}/artifacts/labels.json").json()
    ply = client.get(f"/v1/jobs/{job_id}/artifacts/mesh.ply").content
    m = trimesh.load(io.BytesIO(ply), file_type="ply", process=False)
    return np.asarray(lab["segment_of_face"]), np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64), lab


def test_viewer_shows_segments_deformation_and_pieces(live, browser):
    srv, client, key, job = live
    page, errors = _open(browser, live, job["id"])
    shots = _shots()
    report = client.get(f"/v1/jobs/{job['id']}/report").json()
    S = report["pieces"]
    assert int(page.evaluate("document.body.dataset.segments")) == S
    assert str(S) in page.inner_text("#stats")
    # the verdict heads the panel, as the report has it
    verdict = report["verdict"]
    assert page.is_visible("#verdict")
    assert page.evaluate("document.getElementById('verdict').dataset.manufacturable") == str(
        verdict["manufacturable"]).lower()
    text = page.inner_text("#verdict")
    assert ("Not manufacturable" in text) is (verdict["manufacturable"] is False)
    for r in verdict["reasons"][:12]:
        assert r["check"] in text
    page.screenshot(path=os.path.join(shots, "segments.png"))
    # downloads go through the key too
    import zipfile

    with page.expect_download() as dl:
        page.click("a[data-file='bundle.zip']")
    assert zipfile.ZipFile(dl.value.path()).testzip() is None

    # one colour per segment: the surface's colour buffer holds exactly S colours ...
    colors = np.array(page.evaluate("heightcut.surfaceColors()")).reshape(-1, 3)
    assert len(np.unique(np.round(colors, 5), axis=0)) == S
    # ... and unshaded, the rendered pixels are exactly the segment colours
    page.uncheck("#show-arrows")
    page.uncheck("#shaded")
    seg_rgb = np.array([s["color"] for s in page.evaluate("heightcut.state.index.segments")])
    seen = np.zeros(S, dtype=int)
    stray = 0
    background = np.array([0xE9, 0xEC, 0xEF])
    for k, d in enumerate([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]):
        page.evaluate(f"heightcut.view({d})")
        px = _pixels(page).reshape(-1, 3)
        if k == 4:
            page.screenshot(path=os.path.join(shots, "segments-flat.png"))
        fg = np.abs(px - background).max(1) > 3
        dist = np.abs(px[fg][:, None, :] - seg_rgb[None]).max(2)
        match = dist.min(1) <= 2
        seen += np.bincount(dist.argmin(1)[match], minlength=S)
        stray += int((~match).sum())
        assert match.mean() > 0.9, f"view {d}: only {match.mean():.2%} of the surface pixels are segment colours"
    _, _, F, lab = _labels(client, job["id"])
    area = np.array([s["area"] for s in lab["segments"]])
    big = area / area.sum() > 0.02
    assert (seen[big] > 30).all(), f"segments missing from every view: {np.flatnonzero(big & (seen <= 30))}"
    print(f"segment pixels over six views: {seen.tolist()}, antialiased/other: {stray}")

    # deformation toggle with the deviation legend
    page.check("#shaded")
    before = _pixels(page)
    page.check("#surface-deformed")
    page.check("#color-deviation")
    assert page.evaluate("document.body.dataset.surface") == "deformed"
    assert page.is_visible("#legend")
    maxdev = page.evaluate("heightcut.state.index.max_deviation")
    disp = max(s["max_displacement"] for s in report["deformation"]["segments"])
    # vertices that remeshing dropped count in the report's maximum, not in the viewer's
    assert 0 < maxdev <= disp * (1 + 1e-5) + 1e-7, (maxdev, disp)
    assert page.inner_text("#legend-max").startswith(f"{100 * maxdev:.3g}"[:3])
    after = _pixels(page)
    assert (np.abs(after - before).max(2) > 10).mean() > 0.01  # the view changed
    page.evaluate("heightcut.view([0.6, -1, 0.45])")
    page.screenshot(path=os.path.join(shots, "deformed-deviation.png"))

    # exploded pieces: one per segment, each moved along its own direction
    page.check("#show-pieces")
    page.fill("#explode", "100")
    page.dispatch_event("#explode", "change")
    n = page.evaluate("heightcut.pieces.length")
    assert n == S
    moves = page.evaluate("""heightcut.pieces.map(p => {
        const o = p.mesh.position.clone().sub(p.base);
        return [o.dot(p.dir), o.length()];
    })""")
    for along, length in moves:
        assert along > 0 and abs(along - length) < 1e-9 + 1e-6 * length
    assert page.locator("#piece-list tbody tr").count() == S
    rows = page.inner_text("#piece-list")
    assert rows.count("removable") + rows.count("blocked") >= S
    ch, said = report["channels"], page.inner_text("#channels")
    if ch["cut"]:
        kinds = [c["kind"] for c in ch["channels"]]
        assert f"{kinds.count('sprue')} sprue, {kinds.count('vent')} vents" in said, said
    else:
        assert said.startswith("no sprue"), said
    fs, said = report["fasteners"], page.inner_text("#fasteners")
    if fs["made"]:
        assert f"{len(fs['flanges'])} flanges" in said and f"{len(fs['keys'])} keys" in said, said
    else:
        assert said.startswith("no flanges"), said
    page.screenshot(path=os.path.join(shots, "pieces-exploded.png"))
    assert not errors, errors
    page.close()


def test_painted_stroke_becomes_a_job_without_seam_through_it(live, browser):
    srv, client, key, job = live
    seg, V, F, _ = _labels(client, job["id"])
    from segment.geometry import face_graph, face_normals_areas

    g = face_graph(F)
    N, _ = face_normals_areas(V, F)
    seam = np.flatnonzero(seg[g.dual_i] != seg[g.dual_j])
    assert len(seam), "the first job needs a seam to paint across"
    E = g.edges[g.dual_edge[seam]]
    mid = V[E].mean(1)
    n = N[g.dual_i[seam]] + N[g.dual_j[seam]]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    c = V.mean(0)
    outward = np.einsum("ij,ij->i", (mid - c) / np.linalg.norm(mid - c, axis=1, keepdims=True), n)
    diag = float(np.linalg.norm(V.max(0) - V.min(0)))

    page, errors = _open(browser, live, job["id"])
    page.uncheck("#show-arrows")
    # the most outward-facing seam point that the page's own ray cast hits
    for e in np.argsort(-outward)[:20]:
        page.evaluate(f"heightcut.lookAt({mid[e].tolist()}, {n[e].tolist()}, {0.8 * diag})")
        sp = page.evaluate(f"heightcut.project({mid[e].tolist()})")
        hit = page.evaluate(f"heightcut.hit({sp['x']}, {sp['y']})")
        if hit is not None and np.linalg.norm(np.array(hit) - mid[e]) < 0.01 * diag:
            break
    else:
        pytest.fail("no visible seam point")
    page.check("input[name=brush][value=no_seam]")
    page.fill("#radius", "25")
    page.dispatch_event("#radius", "input")
    page.mouse.move(sp["x"] - 20, sp["y"] - 6)
    page.mouse.down()
    for t in np.linspace(0, 1, 9):
        page.mouse.move(sp["x"] - 20 + 40 * t, sp["y"] - 6 + 12 * t)
    page.mouse.up()
    painted = np.array(page.evaluate("heightcut.paintedFaces('no_seam')"), dtype=np.int64)
    assert len(painted) > 0 and page.inner_text("#count-no_seam") == str(len(painted))
    touch = np.isin(g.dual_i, painted) | np.isin(g.dual_j, painted)
    crossed = int((touch & (seg[g.dual_i] != seg[g.dual_j])).sum())
    assert crossed > 0, "the stroke should cross the first job's seam"
    page.screenshot(path=os.path.join(_shots(), "painted-stroke.png"))

    page.click("#rerun")
    page.wait_for_function("document.body.dataset.rerunJob !== undefined", timeout=20_000)
    page.wait_for_selector("#progress-box:not([hidden])")
    assert page.evaluate(IN_VIEW, "progress-box"), "the re-run's progress is outside the visible panel"
    page.wait_for_function("document.body.dataset.rerunStatus !== undefined", timeout=300_000)
    new_id = page.evaluate("document.body.dataset.rerunJob")
    assert page.evaluate("document.body.dataset.rerunStatus") == "succeeded", page.inner_text("#error")
    new = client.get(f"/v1/jobs/{new_id}").json()
    assert new["from_job"] == job["id"]
    assert sorted(new["params"]["no_seam"][0]["faces"]) == sorted(painted.tolist())
    seg2, V2, F2, _ = _labels(client, new_id)
    np.testing.assert_array_equal(F2, F)  # same mesh.ply, so face indices agree
    after = int((touch & (seg2[g.dual_i] != seg2[g.dual_j])).sum())
    print(f"seam edges touching the stroke ({len(painted)} faces): {crossed} before, {after} after")
    assert after == 0

    assert page.evaluate(IN_VIEW, "rerun-link"), "the re-run's result link is outside the visible panel"
    # the link opens the new job, with the stroke drawn as a constraint
    page.click("#rerun-link")
    page.wait_for_function("document.body.dataset.state === 'ready'", timeout=90_000)
    assert sorted(page.evaluate("heightcut.paintedFaces('no_seam')")) == sorted(painted.tolist())
    page.screenshot(path=os.path.join(_shots(), "rerun-result.png"))
    assert not errors, errors
    page.close()


def test_the_up_axis_is_the_inputs_and_the_users_choice_is_kept(live, browser):
    """spot.obj is taken as Z up; choosing Y turns the model so that +Y is up on screen,
    and the choice survives a reload of the page."""
    _, client, _, job = live
    page, errors = _open(browser, live, job["id"])
    assert page.evaluate("heightcut.state.index.input_up") == "z" and page.evaluate("document.body.dataset.up") == "z"
    _, V, _, _ = _labels(client, job["id"])
    c = V.mean(axis=0)
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))

    def screen_up(axis):
        tip = (c + 0.3 * diag * np.eye(3)[axis]).tolist()
        a, b = page.evaluate(f"heightcut.project({c.tolist()})"), page.evaluate(f"heightcut.project({tip})")
        return a["y"] - b["y"]  # pixels the axis points up on screen

    assert screen_up(2) > 0.7 * max(abs(screen_up(0)), abs(screen_up(1)), 1.0)
    page.check("#up-y")
    assert page.evaluate("document.body.dataset.up") == "y"
    assert screen_up(1) > 0.7 * max(abs(screen_up(0)), abs(screen_up(2)), 1.0)
    page.reload()
    page.wait_for_function("document.body.dataset.state === 'ready'", timeout=90_000)
    assert page.evaluate("document.body.dataset.up") == "y" and page.is_checked("#up-y")
    page.screenshot(path=os.path.join(_shots(), "up-y.png"))
    assert not errors, errors
    page.close()


def test_problem_json_errors_are_shown(live, browser):
    srv, client, key, job = live
    page = browser.new_page(bypass_csp=True)
    page.goto(f"{srv.url}/viewer/jobs/job_does_not_exist")
    page.fill("#key-input", key)
    page.click("#key-form button")
    page.wait_for_function("document.body.dataset.state === 'error'", timeout=30_000)
    text = page.inner_text("#error")
    assert "Not found (404)" in text and "job_does_not_exist" in text
    # a wrong key is refused with the server's reason and asked again
    page2 = browser.new_page(bypass_csp=True)
    page2.goto(f"{srv.url}/viewer/jobs/{job['id']}")
    page2.fill("#key-input", "hc_wrong")
    page2.click("#key-form button")
    page2.wait_for_selector("#key-dialog[open]")
    page2.wait_for_function("document.getElementById('key-reason').textContent.includes('refused')")
    assert "unknown or revoked" in page2.inner_text("#key-reason")
    page2.fill("#key-input", key)
    page2.click("#key-form button")
    page2.wait_for_function("document.body.dataset.state === 'ready'", timeout=90_000)
    page.close()
    page2.close()


def test_painting_stays_fast_at_400k_faces(live, browser):
    """One brush move (ray, stroke and recolouring) costs under 5 ms of script at 400k faces:
    the brush asks a BVH instead of scanning every face, and recolours only what changed."""
    import json as _json

    from app.db import Store
    from app.settings import Settings
    from app.worker import list_artifacts
    from pipeline.artifacts import segment_colors
    from pipeline.viewerdata import write_viewer_data

    srv, client, key, _ = live
    n = 448  # 2 * 447^2 = 399,618 faces
    x = np.linspace(0.0, 200.0, n)
    X, Y = np.meshgrid(x, x, indexing="ij")
    V = np.stack([X, Y, 10.0 * np.sin(X / 20.0) * np.cos(Y / 25.0)], -1).reshape(-1, 3)
    q = (np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None, :]).ravel()
    F = np.concatenate([np.stack([q, q + n, q + n + 1], 1), np.stack([q, q + n + 1, q + 1], 1)]).astype(np.int64)
    seg = (V[F].mean(axis=1)[:, 0] // 50.0).astype(np.int64).clip(0, 3)
    st = Store(Settings(data_dir=srv.data_dir).db_url)
    job = st.create_job(st.key_owner(key), "mesh_synthetic", {}, None).job
    out = os.path.join(Settings(data_dir=srv.data_dir).jobs_dir, job["id"], "out")
    os.makedirs(out)
    write_viewer_data(out, V, F, seg, np.tile([0.0, 0.0, 1.0], (4, 1)), segment_colors(4), "mm", 1e-3)
    verdict = {"manufacturable": True, "reasons": []}
    with open(os.path.join(out, "report.json"), "w") as fh:
        _json.dump({"verdict": {**verdict, "measured": {}}, "schema_version": 2, "unit": "mm", "pieces": 4,
                    "input": {"triangles": len(F)}, "timings_s": {}}, fh)
    claim = st.claim(job["id"], "test")
    assert st.finish(job["id"], claim.lease, "succeeded", artifacts=list_artifacts(out), verdict=verdict)
    page, errors = _open(browser, live, job["id"])
    assert page.evaluate("heightcut.state.index.faces") == len(F)
    page.evaluate("heightcut.view([0, 0, 1])")
    pts = [page.evaluate(f"heightcut.project([{a}, {b}, 0])") for a, b in zip(np.linspace(20, 180, 60),
                                                                              np.linspace(30, 170, 60), strict=True)]
    ms = np.array(page.evaluate("(pts) => heightcut.timePaint(pts)", [[p["x"], p["y"]] for p in pts]))
    painted = len(page.evaluate("heightcut.paintedFaces('no_seam')"))
    print(f"400k faces: brush move median {np.median(ms):.2f} ms, max {ms.max():.2f} ms, {painted} faces painted")
    assert painted > 1000 and int(page.inner_text("#count-no_seam")) == painted
    assert np.median(ms) < 5.0, ms
    assert not errors, errors
    page.close()
