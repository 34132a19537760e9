// heightcut job viewer: segmentation, deformation, mold pieces, constraint painting (Sec. 5.3).
// Talks only to the service's /v1 API; three.js is vendored (no CDN), see vendor/three/VERSION.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { INTERSECTED, MeshBVH, NOT_INTERSECTED, acceleratedRaycast } from 'three-mesh-bvh';

const $ = (id) => document.getElementById(id);
const KEY = 'heightcut.apiKey';
const UP_KEY = 'heightcut.up';  // the up axis the user chose, kept for the session
const TERMINAL = new Set(['succeeded', 'failed', 'canceled']);
const params = new URLSearchParams(location.search);

// ---------------------------------------------------------------- API and errors

class ProblemError extends Error {
  constructor(problem) { super(problem.detail || problem.title); this.problem = problem; }
}

async function problemOf(resp) {
  const type = resp.headers.get('content-type') || '';
  const text = await resp.text();
  if (type.includes('json')) {
    try { return { status: resp.status, ...JSON.parse(text) }; } catch (e) { /* fall through */ }
  }
  return { title: resp.statusText || 'Request failed', status: resp.status, detail: text.slice(0, 400) };
}

let keyPrompt = null;
function askKey(reason) {
  if (keyPrompt) return keyPrompt;
  const dlg = $('key-dialog');
  $('key-reason').textContent = reason;
  $('key-input').value = '';
  keyPrompt = new Promise((resolve) => {
    $('key-form').onsubmit = () => {
      sessionStorage.setItem(KEY, $('key-input').value.trim());
      keyPrompt = null;
      resolve();
    };
  });
  dlg.showModal();
  return keyPrompt;
}

async function api(path, opts = {}, as = 'json') {
  for (;;) {
    const headers = new Headers(opts.headers || {});
    const key = sessionStorage.getItem(KEY);
    if (key) headers.set('Authorization', `Bearer ${key}`);
    let resp;
    try {
      resp = await fetch(path, { ...opts, headers });
    } catch (err) {
      throw new ProblemError({ title: 'Network error', status: 0, detail: `${path}: ${err}` });
    }
    if (resp.status === 401) {
      const p = await problemOf(resp);
      await askKey(key ? `The key was refused (${p.detail || p.title}). Enter another one.`
                       : 'This server needs an API key. It is kept for this tab only.');
      continue;
    }
    if (!resp.ok) throw new ProblemError(await problemOf(resp));
    if (as === 'json') return resp.json();
    if (as === 'buffer') return resp.arrayBuffer();
    return resp;
  }
}

function showProblem(p) {
  const box = $('error');
  box.replaceChildren();
  const h = document.createElement('h3');
  h.textContent = p.status ? `${p.title || 'Error'} (${p.status})` : (p.title || 'Error');
  box.append(h);
  if (p.detail) { const d = document.createElement('div'); d.textContent = p.detail; box.append(d); }
  if (Array.isArray(p.errors) && p.errors.length) {
    const pre = document.createElement('pre');
    pre.textContent = p.errors.map((e) => `${(e.loc || []).join('.')}: ${e.msg}`).join('\n');
    box.append(pre);
  }
  box.hidden = false;
  document.body.dataset.error = p.title || 'error';
}

function fail(err) {
  console.warn(err);
  showProblem(err instanceof ProblemError ? err.problem : { title: 'Viewer error', detail: String(err) });
}

function clearProblem() { $('error').hidden = true; delete document.body.dataset.error; }

// ---------------------------------------------------------------- formatting

const fmt = (x, d = 3) => (x === null || x === undefined) ? '—' : (typeof x === 'number' ? Number(x.toPrecision(d)).toString() : String(x));
const pct = (x) => (x === null || x === undefined) ? '—' : `${(100 * x).toPrecision(3)} %`;

function row(tbody, label, value, cls) {
  const tr = document.createElement('tr');
  const a = document.createElement('td'); a.textContent = label;
  const b = document.createElement('td'); b.textContent = value; b.className = `num ${cls || ''}`;
  tr.append(a, b); tbody.append(tr);
}

// Sequential heat map (ColorBrewer YlOrRd, light = undisplaced); t in [0, 1] -> sRGB in [0, 1].
const HEAT = [[255, 255, 229], [254, 227, 145], [254, 153, 41], [236, 112, 20], [204, 76, 2], [140, 45, 4]];
function heat(t) {
  t = Math.min(1, Math.max(0, t)) * (HEAT.length - 1);
  const i = Math.min(HEAT.length - 2, Math.floor(t)), u = t - i;
  return HEAT[i].map((c, k) => (c + u * (HEAT[i + 1][k] - c)) / 255);
}

// ---------------------------------------------------------------- viewer data

function decode(index, buffer) {
  const out = {};
  const types = { f4: Float32Array, u4: Uint32Array, i4: Int32Array };
  for (const [name, spec] of Object.entries(index.arrays)) {
    const n = spec.shape.reduce((a, b) => a * b, 1);
    out[name] = new types[spec.dtype](buffer, spec.offset, n);
  }
  return out;
}

const srgb = (c) => { const k = new THREE.Color(); k.setRGB(c[0] / 255, c[1] / 255, c[2] / 255, THREE.SRGBColorSpace); return k; };

/** Non-indexed triangle soup (one colour per corner, flat shading) of faces F over vertices V. */
function soup(V, F) {
  const m = F.length / 3;
  const pos = new Float32Array(m * 9);
  for (let i = 0; i < m * 3; i++) {
    const v = F[i] * 3;
    pos[i * 3] = V[v]; pos[i * 3 + 1] = V[v + 1]; pos[i * 3 + 2] = V[v + 2];
  }
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.BufferAttribute(pos, 3));
  g.setAttribute('color', new THREE.BufferAttribute(new Float32Array(m * 9), 3));
  g.computeVertexNormals();
  g.computeBoundingSphere();
  return g;
}

// ---------------------------------------------------------------- the job page

const state = {
  job: null, report: null, index: null, data: null,
  surface: 'original', color: 'segments', shaded: true,
  painted: null, brush: 'off', painting: false, lastHit: null,
};

let renderer, scene, camera, controls, root, world, surfaceMeshes = {}, arrows, pieces = [];
let centroids = null;

function initScene() {
  const host = $('view');
  renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(window.devicePixelRatio);
  host.append(renderer.domElement);
  scene = new THREE.Scene();
  scene.background = new THREE.Color(0xe9ecef);
  camera = new THREE.PerspectiveCamera(35, 1, 1e-4, 1e4);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x8090a0, 1.6));
  const key = new THREE.DirectionalLight(0xffffff, 1.6);
  key.position.set(0.5, 1, 0.8);
  camera.add(key);
  scene.add(camera);
  // everything shown hangs from root: its rotation turns the chosen up axis to the screen's up
  root = new THREE.Group();
  root.name = 'up-root';
  root.matrixAutoUpdate = false;
  scene.add(root);
  controls = new OrbitControls(camera, renderer.domElement);
  controls.enableDamping = false;
  controls.addEventListener('change', render);
  const resize = () => {
    const w = host.clientWidth, h = host.clientHeight;
    renderer.setSize(w, h, false);
    camera.aspect = w / Math.max(h, 1);
    camera.updateProjectionMatrix();
    render();
  };
  new ResizeObserver(resize).observe(host);
  resize();
}

function render() { if (renderer) renderer.render(scene, camera); }

let renderQueued = false;
/** Render at the next frame, once however many changes come before it (brush moves). */
function requestRender() {
  if (renderQueued) return;
  renderQueued = true;
  requestAnimationFrame(() => { renderQueued = false; render(); });
}

function worldMatrix(index) {
  const s = index.unit_to_m, y = index.y_up;
  const m = new THREE.Matrix4();
  m.set(y[0][0] * s, y[0][1] * s, y[0][2] * s, 0,
        y[1][0] * s, y[1][1] * s, y[1][2] * s, 0,
        y[2][0] * s, y[2][1] * s, y[2][2] * s, 0,
        0, 0, 0, 1);
  return m;
}

/** Direction given in input coordinates, in the frame of root's children (input Z up, glTF). */
function toLocal(d) {
  const y = state.index.y_up;
  return new THREE.Vector3(
    y[0][0] * d[0] + y[0][1] * d[1] + y[0][2] * d[2],
    y[1][0] * d[0] + y[1][1] * d[1] + y[1][2] * d[2],
    y[2][0] * d[0] + y[2][1] * d[1] + y[2][2] * d[2]).normalize();
}

/** Direction given in input coordinates, on screen (after the up-axis choice). */
function toView(d) { return toLocal(d).applyMatrix4(root.matrix).normalize(); }

/** root's rotation for an input whose up axis is ``up`` ('z': as is; 'y': undo the Z-up to Y-up turn). */
function upMatrix(up) {
  const m = new THREE.Matrix4();
  if (up === 'y') {
    const y = state.index.y_up;  // a rotation: its inverse is its transpose
    m.set(y[0][0], y[1][0], y[2][0], 0, y[0][1], y[1][1], y[2][1], 0, y[0][2], y[1][2], y[2][2], 0, 0, 0, 0, 1);
  }
  return m;
}

function setUp(up) {
  state.up = up;
  sessionStorage.setItem(UP_KEY, up);
  for (const r of document.querySelectorAll('input[name=up]')) r.checked = r.value === up;
  root.matrix.copy(upMatrix(up));
  root.updateMatrixWorld(true);
  document.body.dataset.up = up;
  frame();
}

function material() {
  return state.shaded
    ? new THREE.MeshStandardMaterial({ vertexColors: true, flatShading: true, side: THREE.DoubleSide, roughness: 0.9, metalness: 0 })
    : new THREE.MeshBasicMaterial({ vertexColors: true, side: THREE.DoubleSide });
}

function buildSurfaces() {
  const { index, data } = state;
  world = new THREE.Group();
  world.matrixAutoUpdate = false;
  world.matrix.copy(worldMatrix(index));
  root.add(world);
  surfaceMeshes.original = new THREE.Mesh(soup(data.V, data.F), material());
  surfaceMeshes.original.name = 'surface-original';
  // a BVH (three-mesh-bvh) makes the brush's ray and sphere queries logarithmic, not a scan of every face
  const g0 = surfaceMeshes.original.geometry;
  g0.boundsTree = new MeshBVH(g0);
  surfaceMeshes.original.raycast = acceleratedRaycast;
  world.add(surfaceMeshes.original);
  if (data.V_deformed) {
    surfaceMeshes.deformed = new THREE.Mesh(soup(data.V_deformed, data.F_deformed), material());
    surfaceMeshes.deformed.name = 'surface-deformed';
    surfaceMeshes.deformed.visible = false;
    world.add(surfaceMeshes.deformed);
  }
  // face centroids (input units) for the brush
  const m = index.faces, V = data.V, F = data.F;
  centroids = new Float32Array(m * 3);
  for (let f = 0; f < m; f++) {
    for (let k = 0; k < 3; k++) {
      const v = F[3 * f + k] * 3;
      centroids[3 * f] += V[v] / 3; centroids[3 * f + 1] += V[v + 1] / 3; centroids[3 * f + 2] += V[v + 2] / 3;
    }
  }
  // one arrow per segment, from its area-weighted centroid along its direction
  arrows = new THREE.Group();
  arrows.name = 'directions';
  const S = index.segments.length;
  const acc = new Float64Array(S * 4);
  const a = new THREE.Vector3(), b = new THREE.Vector3(), c = new THREE.Vector3();
  for (let f = 0; f < m; f++) {
    a.fromArray(V, F[3 * f] * 3); b.fromArray(V, F[3 * f + 1] * 3); c.fromArray(V, F[3 * f + 2] * 3);
    const area = b.clone().sub(a).cross(c.clone().sub(a)).length() / 2;
    const s = data.segment[f];
    acc[4 * s] += area * centroids[3 * f]; acc[4 * s + 1] += area * centroids[3 * f + 1];
    acc[4 * s + 2] += area * centroids[3 * f + 2]; acc[4 * s + 3] += area;
  }
  const wm = worldMatrix(index);
  const len = 0.3 * index.diagonal * index.unit_to_m;
  for (const seg of index.segments) {
    const s = seg.id, w = Math.max(acc[4 * s + 3], 1e-300);
    const origin = new THREE.Vector3(acc[4 * s] / w, acc[4 * s + 1] / w, acc[4 * s + 2] / w).applyMatrix4(wm);
    const arrow = new THREE.ArrowHelper(toLocal(seg.direction), origin, len, srgb(seg.color).getHex(), 0.25 * len, 0.12 * len);
    arrow.name = `direction-${s}`;
    arrows.add(arrow);
  }
  root.add(arrows);
  recolor();
  frame();
}

/** The colour of corner k of face f of a surface ('original' or 'deformed'). */
function cornerColor(which, f, k, pal) {
  const { data, painted } = state;
  const F = which === 'original' ? data.F : data.F_deformed;
  const seg = which === 'original' ? data.segment : data.segment_d;
  let c = state.color === 'deviation' && data.deviation ? pal.dev(F[3 * f + k]) : pal.seg[seg[f]];
  if (which === 'original' && painted) {
    const ns = painted.no_seam[f], nd = painted.no_deform[f];
    if (ns && nd) c = pal.both; else if (ns) c = pal.seam; else if (nd) c = pal.deform;
  }
  return c;
}

function palette() {
  const { index, data } = state;
  const dev = data.deviation, scale = Math.max(index.max_deviation, 1e-12);
  return {
    seg: index.segments.map((s) => srgb(s.color)),
    dev: (v) => { const t = heat(dev[v] / scale); return srgb([t[0] * 255, t[1] * 255, t[2] * 255]); },
    seam: srgb([244, 244, 244]), deform: srgb([64, 64, 64]), both: srgb([150, 150, 150]),
  };
}

/** Write the colours of ``faces`` (an iterable of face indices; null: every face) of one surface. */
function writeColors(which, faces, pal) {
  const col = surfaceMeshes[which].geometry.getAttribute('color');
  const arr = col.array;
  let lo = Infinity, hi = -1;
  for (const f of faces ?? Array.from({ length: arr.length / 9 }, (_, i) => i)) {
    for (let k = 0; k < 3; k++) {
      const c = cornerColor(which, f, k, pal), o = 9 * f + 3 * k;
      arr[o] = c.r; arr[o + 1] = c.g; arr[o + 2] = c.b;
    }
    if (f < lo) lo = f;
    if (f > hi) hi = f;
  }
  if (hi >= lo) { col.clearUpdateRanges(); col.addUpdateRange(9 * lo, 9 * (hi - lo + 1)); col.needsUpdate = true; }
}

function recolor() {
  const pal = palette();
  for (const which of Object.keys(surfaceMeshes)) writeColors(which, null, pal);
  $('legend').hidden = state.color !== 'deviation';
  render();
}

/** Fit the camera to the surface (and the pieces, where shown), keeping the view direction if asked. */
function frame(keepDirection = false) {
  const box = new THREE.Box3().setFromObject(surfaceMeshes.original);
  const shown = scene.getObjectByName('pieces');
  if (shown && shown.visible) box.expandByObject(shown);
  const sphere = box.getBoundingSphere(new THREE.Sphere());
  const r = Math.max(sphere.radius, 1e-9);
  const dir = keepDirection ? camera.position.clone().sub(controls.target).normalize() : new THREE.Vector3(0.6, 0.45, 1).normalize();
  controls.target.copy(sphere.center);
  camera.near = r / 100; camera.far = r * 100;
  camera.position.copy(sphere.center).addScaledVector(dir, r / Math.tan(THREE.MathUtils.degToRad(camera.fov / 2)) * 1.1);
  camera.updateProjectionMatrix();
  controls.update();
  render();
}

function setSurface(which) {
  if (which === 'deformed' && !surfaceMeshes.deformed) return;
  state.surface = which;
  surfaceMeshes.original.visible = which === 'original' && $('show-surface').checked;
  if (surfaceMeshes.deformed) surfaceMeshes.deformed.visible = which === 'deformed' && $('show-surface').checked;
  document.body.dataset.surface = which;
  render();
}

function setShaded(on) {
  state.shaded = on;
  for (const m of Object.values(surfaceMeshes)) { m.material.dispose(); m.material = material(); }
  for (const p of pieces) p.mesh.traverse((o) => { if (o.isMesh) o.material = pieceMaterial(p.segment); });
  render();
}

// ---------------------------------------------------------------- pieces

function pieceMaterial(s) {
  const c = srgb(state.index.segments[s].color);
  return state.shaded
    ? new THREE.MeshStandardMaterial({ color: c, roughness: 0.8, metalness: 0, side: THREE.DoubleSide })
    : new THREE.MeshBasicMaterial({ color: c, side: THREE.DoubleSide });
}

async function loadPieces(buffer) {
  const gltf = await new GLTFLoader().parseAsync(buffer, '');
  const found = new Map();
  gltf.scene.traverse((o) => {
    const m = /^piece_(\d+)$/.exec(o.name);
    if (m && !found.has(+m[1])) found.set(+m[1], o);
  });
  gltf.scene.name = 'pieces';
  gltf.scene.visible = false;
  root.add(gltf.scene);
  const mold = state.report.mold || {};
  const per = new Map((mold.pieces || []).map((p) => [p.piece, p]));
  pieces = [...found.entries()].sort((a, b) => a[0] - b[0]).map(([s, obj]) => {
    obj.traverse((o) => { if (o.isMesh) o.material = pieceMaterial(s); });
    return { segment: s, mesh: obj, base: obj.position.clone(), dir: toLocal(state.index.segments[s].direction), info: per.get(s) || {} };
  });
  const tbody = $('piece-list').querySelector('tbody');
  tbody.replaceChildren();
  for (const p of pieces) {
    const tr = document.createElement('tr');
    const vis = document.createElement('input');
    vis.type = 'checkbox'; vis.checked = true; vis.dataset.piece = p.segment;
    vis.onchange = () => { p.mesh.visible = vis.checked; render(); };
    const c0 = document.createElement('td'); c0.append(vis);
    const c1 = document.createElement('td');
    const sw = document.createElement('span'); sw.className = 'swatch';
    sw.style.background = `rgb(${state.index.segments[p.segment].color.join(',')})`;
    c1.append(sw, ` ${p.segment}`);
    const c2 = document.createElement('td'); c2.className = 'num';
    c2.textContent = p.info.order === null || p.info.order === undefined ? '—' : String(p.info.order + 1);
    const c3 = document.createElement('td');
    if (p.info.removable) { c3.textContent = 'removable'; c3.className = 'good'; }
    else if (p.info.removable === false) {
      const by = (p.info.blocked_by || []).join(', ');
      c3.textContent = `blocked${by ? ` by ${by}` : ''}${p.info.blocked_by_cast ? ' (cast)' : ''}`;
      c3.className = 'bad';
    } else c3.textContent = '—';
    if (p.info.watertight === false) c3.textContent += ', not watertight';
    const c4 = document.createElement('td');
    const counts = new Map();
    for (const f of p.info.features || []) counts.set(f.kind, (counts.get(f.kind) || 0) + 1);
    c4.textContent = counts.size ? [...counts].map(([k, n]) => (n > 1 ? `${n} ${k}s` : k)).join(', ') : '—';
    tr.append(c0, c1, c2, c3, c4);
    tbody.append(tr);
  }
  const order = mold.removal_order || [];
  $('removal').textContent = !mold.pieces ? ''
    : mold.mode === 'mill' ? 'milled parts (glued, not removed): no removal order'
    : `removal order: ${order.length ? order.join(' → ') : 'none'}${mold.all_removable ? '' : ' (not every piece comes out)'}`;
  const ch = state.report.channels;
  $('channels').textContent = !ch ? ''
    : !ch.cut ? `no sprue or vents: ${ch.skipped}`
    : `poured with up = (${ch.pour_direction.map((x) => x.toFixed(2)).join(', ')}): `
      + `${ch.channels.filter((c) => c.kind === 'sprue').length} sprue, ${ch.channels.filter((c) => c.kind === 'vent').length} vents`
      + (ch.vents_missing.length ? `, ${ch.vents_missing.length} air traps without a vent` : '');
  const fs = state.report.fasteners;
  $('fasteners').textContent = !fs ? ''
    : !fs.made ? `no flanges or keys: ${fs.skipped}`
    : `${fs.flanges.length} flanges (${fs.flanges.filter((f) => f.bolt_hole).length} with a bolt hole), `
      + `${fs.keys.length} keys; ${fs.pairs.filter((p) => p.bolts === 0).length} of ${fs.pairs.length} `
      + 'neighbouring pairs without a bolt (clamp or strap them)';
  $('pieces-box').hidden = false;
}

function setExplode(t) {
  const dist = 0.5 * t * state.index.diagonal * state.index.unit_to_m;
  for (const p of pieces) p.mesh.position.copy(p.base).addScaledVector(p.dir, dist);
  document.body.dataset.explode = String(t);
  render();
}

function showPieces(on) {
  const shown = scene.getObjectByName('pieces');
  if (shown) shown.visible = on;
  document.body.dataset.pieces = on ? 'shown' : 'hidden';
  frame(true);
}

// ---------------------------------------------------------------- painting (Sec. 5.3)

const raycaster = new THREE.Raycaster();
raycaster.firstHitOnly = true;  // three-mesh-bvh: the nearest hit only

function brushRadius() { return (+$('radius').value / 1000) * state.index.diagonal; }

function hitAt(clientX, clientY) {
  const rect = renderer.domElement.getBoundingClientRect();
  const ndc = new THREE.Vector2(((clientX - rect.left) / rect.width) * 2 - 1, -((clientY - rect.top) / rect.height) * 2 + 1);
  raycaster.setFromCamera(ndc, camera);
  const hits = raycaster.intersectObject(surfaceMeshes.original, false);
  if (!hits.length) return null;
  return world.worldToLocal(hits[0].point.clone());  // input units
}

/** Paint (or erase) every face whose centroid lies within the brush of p (input units); adds them to ``changed``. */
function paintAround(p, changed) {
  const r = brushRadius(), r2 = r * r, painted = state.painted;
  const g = surfaceMeshes.original.geometry, index = g.index.array;
  g.boundsTree.shapecast({
    intersectsBounds: (box) => (box.distanceToPoint(p) <= r ? INTERSECTED : NOT_INTERSECTED),
    intersectsTriangle: (_tri, t) => {
      const f = Math.floor(index[3 * t] / 3);  // the soup's corners 3f, 3f+1, 3f+2 are face f's
      const dx = centroids[3 * f] - p.x, dy = centroids[3 * f + 1] - p.y, dz = centroids[3 * f + 2] - p.z;
      if (dx * dx + dy * dy + dz * dz > r2) return false;
      for (const k of ['no_seam', 'no_deform']) {
        const v = state.brush === 'erase' ? 0 : (state.brush === k ? 1 : painted[k][f]);
        if (painted[k][f] !== v) { state.counts[k] += v - painted[k][f]; painted[k][f] = v; changed.add(f); }
      }
      return false;
    },
  });
}

/** One brush move to p: paint along the segment from the last hit, recolour only the faces that changed. */
function paintStroke(p) {
  const last = state.lastHit, r = brushRadius(), changed = new Set();
  if (last) {
    const steps = Math.min(64, Math.ceil(last.distanceTo(p) / (0.5 * r)));
    for (let i = 1; i < steps; i++) paintAround(last.clone().lerp(p, i / steps), changed);
  }
  paintAround(p, changed);
  state.lastHit = p;
  if (changed.size) { writeColors('original', changed, palette()); requestRender(); }
  updateCounts();
}

function countPainted() {
  for (const k of ['no_seam', 'no_deform']) { let n = 0; for (const x of state.painted[k]) n += x; state.counts[k] = n; }
}

function updateCounts() {
  for (const k of ['no_seam', 'no_deform']) $(`count-${k}`).textContent = String(state.counts[k]);
}

function setBrush(b) {
  state.brush = b;
  controls.mouseButtons.LEFT = b === 'off' ? THREE.MOUSE.ROTATE : null;
  controls.mouseButtons.RIGHT = b === 'off' ? THREE.MOUSE.PAN : THREE.MOUSE.ROTATE;
  if (b !== 'off' && state.surface !== 'original') {
    document.querySelector('input[name=surface][value=original]').checked = true;
    setSurface('original');
  }
  renderer.domElement.style.cursor = b === 'off' ? '' : 'crosshair';
}

function initPainting() {
  const m = state.index.faces;
  state.painted = { no_seam: new Uint8Array(m), no_deform: new Uint8Array(m) };
  for (const f of state.data.no_seam) state.painted.no_seam[f] = 1;
  for (const f of state.data.no_deform) state.painted.no_deform[f] = 1;
  state.counts = { no_seam: 0, no_deform: 0 };
  countPainted();
  const el = renderer.domElement;
  el.addEventListener('pointerdown', (e) => {
    if (state.brush === 'off' || e.button !== 0) return;
    state.painting = true; state.lastHit = null;
    el.setPointerCapture(e.pointerId);
    const p = hitAt(e.clientX, e.clientY);
    if (p) paintStroke(p);
  });
  el.addEventListener('pointermove', (e) => {
    if (!state.painting) return;
    const p = hitAt(e.clientX, e.clientY);
    if (p) paintStroke(p); else state.lastHit = null;
  });
  const end = () => { state.painting = false; state.lastHit = null; };
  el.addEventListener('pointerup', end);
  el.addEventListener('pointercancel', end);
  const showRadius = () => { $('radius-text').textContent = `${fmt(brushRadius(), 3)} ${state.index.unit}`; };
  $('radius').oninput = showRadius; showRadius();
  for (const r of document.querySelectorAll('input[name=brush]')) r.onchange = () => setBrush(r.value);
  $('clear-paint').onclick = () => {
    state.painted.no_seam.fill(0); state.painted.no_deform.fill(0); countPainted(); recolor(); updateCounts();
  };
  $('rerun').onclick = () => rerun().catch(fail);
  updateCounts();
  $('paint-box').hidden = false;
}

function facesOf(mask) { const out = []; for (let f = 0; f < mask.length; f++) if (mask[f]) out.push(f); return out; }

async function rerun() {
  clearProblem();
  const job = state.job;
  const region = (mask) => { const faces = facesOf(mask); return faces.length ? [{ name: 'painted', faces }] : []; };
  const body = {
    mesh_id: job.mesh_id,
    from_job: job.id,
    params: { ...job.params, no_seam: region(state.painted.no_seam), no_deform: region(state.painted.no_deform) },
  };
  $('rerun').disabled = true;
  try {
    const created = await api('/v1/jobs', { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(body) });
    document.body.dataset.rerunJob = created.id;
    const done = await follow(created, `Re-run ${created.id.slice(0, 8)}`);
    document.body.dataset.rerunStatus = done.status;
    const a = document.createElement('a');
    a.href = `/viewer/jobs/${done.id}`; a.id = 'rerun-link'; a.textContent = `open job ${done.id.slice(0, 8)} (${done.status})`;
    $('progress-text').replaceChildren(a);
    a.scrollIntoView({ block: 'nearest' });
    if (done.status !== 'succeeded') showProblem(done.error || { title: `Job ${done.status}` });
  } finally {
    $('rerun').disabled = false;
  }
}

// ---------------------------------------------------------------- progress

async function follow(job, title) {
  $('progress-box').hidden = false;
  $('progress-box').scrollIntoView({ block: 'nearest' });
  $('progress-title').textContent = title;
  for (;;) {
    const p = job.progress || {};
    $('progress').value = p.overall_percent ?? p.percent ?? 0;
    $('progress-text').textContent = `${job.status}${p.stage ? ` · ${p.stage}` : ''} · ${fmt(p.percent || 0, 3)} %${p.message ? ` · ${p.message}` : ''}`;
    if (TERMINAL.has(job.status)) return job;
    await new Promise((r) => setTimeout(r, 1000));
    job = await api(`/v1/jobs/${job.id}`);
  }
}

// ---------------------------------------------------------------- numbers

// The verdict first: a mold that cannot be made must not look like a result.
function showVerdict(v) {
  const box = $('verdict');
  box.replaceChildren();
  if (!v) { box.hidden = true; return; }
  const h = document.createElement('h3');
  const ok = v.manufacturable === true;
  h.textContent = ok ? 'Manufacturable' : (v.manufacturable === false ? 'Not manufacturable' : 'Not checked');
  box.append(h);
  if (v.reasons && v.reasons.length) {
    const ul = document.createElement('ul');
    for (const r of v.reasons.slice(0, 12)) {
      const li = document.createElement('li');
      li.textContent = `${r.check}: ${r.detail}`;
      ul.append(li);
    }
    if (v.reasons.length > 12) {
      const li = document.createElement('li'); li.textContent = `and ${v.reasons.length - 12} more (report.json)`; ul.append(li);
    }
    box.append(ul);
  }
  box.className = ok ? 'ok' : 'bad';
  box.dataset.manufacturable = String(v.manufacturable);
  box.hidden = false;
}

function showNumbers() {
  const rep = state.report, tb = $('stats').querySelector('tbody');
  tb.replaceChildren();
  const unit = rep.params ? rep.params.unit : '';
  row(tb, 'mode', rep.params ? rep.params.mode : '—');
  row(tb, 'triangles', rep.input ? rep.input.triangles : '—');
  row(tb, 'pieces', rep.pieces);
  row(tb, 'seam length', `${fmt(rep.seam_length, 4)} ${unit}`);
  const hv = rep.energy ? rep.energy.hard_violations : null;
  row(tb, 'Eq. 4 seam violations', hv === null || hv === undefined ? '—' : String(hv), hv ? 'bad' : 'good');
  if (rep.energy) row(tb, 'energy (seam + labels)', fmt(rep.energy.finite_part, 4));
  if (rep.deformation) {
    // the same number as the CLI's "max deviation": the verdict's two-sided distance, input to cast
    const vd = rep.verdict && rep.verdict.measured ? rep.verdict.measured.deviation : null;
    row(tb, 'max deviation / diagonal', pct(vd ? vd.max_deviation_fraction : rep.deformation.hausdorff_fraction));
    row(tb, 'max vertex displacement', pct(state.index.max_deviation));
    const bad = rep.deformation.failing_segments || [];
    row(tb, 'height fields', bad.length ? `${bad.length} segment(s) fail: ${bad.join(', ')}` : 'all', bad.length ? 'bad' : 'good');
  }
  if (rep.mold) {
    row(tb, 'valid pieces', `${rep.mold.valid_pieces} / ${rep.pieces}`, rep.mold.valid_pieces === rep.pieces ? 'good' : 'bad');
    if (rep.mold.all_removable !== null && rep.mold.all_removable !== undefined) {
      row(tb, 'all removable', rep.mold.all_removable ? 'yes' : 'no', rep.mold.all_removable ? 'good' : 'bad');
    }
    if (rep.mold.cavity) {
      const ok = rep.mold.cavity_matches_cast;
      row(tb, 'cavity vs cast', rep.mold.cavity.cavity_volume > 0 ? `${pct(rep.mold.cavity.relative_difference)} off` : 'not enclosed', ok ? 'good' : 'bad');
    }
    if (rep.mold.contact_walls && rep.mold.contact_walls.line_contact_edges) {
      row(tb, 'line-contact seam edges', rep.mold.contact_walls.line_contact_edges, 'bad');
    }
    row(tb, 'piece overlaps', (rep.mold.piece_overlaps || []).length, (rep.mold.piece_overlaps || []).length ? 'bad' : 'good');
  }
  const tt = $('timings').querySelector('tbody');
  tt.replaceChildren();
  let total = 0;
  for (const [k, v] of Object.entries(rep.timings_s || {})) { row(tt, k, `${fmt(v, 3)} s`); total += v; }
  row(tt, 'total', `${fmt(total, 3)} s`);
  $('legend-max').textContent = pct(state.index.max_deviation);
  const sl = $('segments-legend');
  sl.replaceChildren();
  for (const s of state.index.segments) {
    const d = document.createElement('div'); d.className = 'row muted';
    const sw = document.createElement('span'); sw.className = 'swatch'; sw.style.background = `rgb(${s.color.join(',')})`;
    d.append(sw, `segment ${s.id}: d = (${s.direction.map((x) => x.toFixed(2)).join(', ')})`);
    sl.append(d);
  }
  $('numbers').hidden = false;
}

// ---------------------------------------------------------------- downloads

/** Links that fetch an artifact with the key (plain links cannot send it) and save it. */
function showFiles(job) {
  const box = $('file-list');
  box.replaceChildren();
  const names = new Set((job.artifacts || []).map((a) => a.name));
  const wanted = [['bundle.zip', `/v1/jobs/${job.id}/bundle.zip`], ...['report.json', 'assembly.3mf', 'preview.glb',
    'mill/manifest.json', 'print/manifest.json'].filter((n) => names.has(n)).map((n) => [n, `/v1/jobs/${job.id}/artifacts/${n}`])];
  for (const [name, url] of wanted) {
    const a = document.createElement('a');
    a.href = '#'; a.textContent = name; a.dataset.file = name;
    a.onclick = async (ev) => {
      ev.preventDefault();
      try {
        const blob = await (await api(url, {}, 'response')).blob();
        const link = document.createElement('a');
        link.href = URL.createObjectURL(blob);
        link.download = `${job.id}-${name.replace('/', '-')}`;
        link.click();
        setTimeout(() => URL.revokeObjectURL(link.href), 10_000);
      } catch (err) { fail(err); }
    };
    box.append(a);
  }
  $('files').hidden = false;
}

// ---------------------------------------------------------------- pages

async function openJob(id) {
  $('job-title').textContent = `job ${id}`;
  let job = await api(`/v1/jobs/${id}`);
  state.job = job;
  if (!TERMINAL.has(job.status)) job = state.job = await follow(job, 'Running');
  $('job-title').textContent = `job ${id.slice(0, 8)} · ${job.status}`;
  if (job.status !== 'succeeded') {
    showProblem(job.error || { title: `Job ${job.status}`, detail: 'There are no results to show.' });
    document.body.dataset.state = job.status;
    return;
  }
  $('progress-box').hidden = true;
  showVerdict(job.verdict);
  const names = new Set((job.artifacts || []).map((a) => a.name));
  if (!names.has('viewer.json')) {
    showProblem({ title: 'No viewer data', detail: 'This job has no viewer.json (it ran before the viewer existed, or stopped before segmentation). Its files are still in bundle.zip.' });
    document.body.dataset.state = 'no-data';
    return;
  }
  const art = (n) => `/v1/jobs/${id}/artifacts/${n}`;
  const [report, index, buffer] = await Promise.all([
    api(`/v1/jobs/${id}/report`), api(art('viewer.json')), api(art('viewer.bin'), {}, 'buffer')]);
  Object.assign(state, { report, index, data: decode(index, buffer) });
  initScene();
  buildSurfaces();
  showNumbers();
  showFiles(job);
  $('view-controls').hidden = false;
  $('surface-deformed').disabled = !state.data.V_deformed;
  $('color-deviation').disabled = !state.data.deviation;
  for (const r of document.querySelectorAll('input[name=surface]')) r.onchange = () => setSurface(r.value);
  for (const r of document.querySelectorAll('input[name=color]')) r.onchange = () => { state.color = r.value; recolor(); };
  $('show-surface').onchange = () => setSurface(state.surface);
  $('show-arrows').onchange = () => { arrows.visible = $('show-arrows').checked; render(); };
  for (const r of document.querySelectorAll('input[name=up]')) r.onchange = () => setUp(r.value);
  setUp(sessionStorage.getItem(UP_KEY) || index.input_up || 'z');
  initPainting();
  if (names.has('preview.glb')) {
    await loadPieces(await api(art('preview.glb'), {}, 'buffer'));
    $('show-pieces').onchange = () => showPieces($('show-pieces').checked);
    $('explode').oninput = () => setExplode(+$('explode').value / 100);
    $('explode').onchange = () => frame(true);
  }
  $('shaded').onchange = () => setShaded($('shaded').checked);
  if (params.get('shading') === 'flat') { $('shaded').checked = false; setShaded(false); }
  setSurface('original');
  document.body.dataset.segments = String(index.segments.length);
  document.body.dataset.state = 'ready';
}

async function listJobs(cursor) {
  $('job-title').textContent = 'jobs';
  $('jobs').hidden = false;
  const page = await api(`/v1/jobs?limit=50${cursor ? `&cursor=${encodeURIComponent(cursor)}` : ''}`);
  const tb = $('job-list').querySelector('tbody');
  for (const j of page.items || []) {
    const tr = document.createElement('tr');
    const a = document.createElement('a'); a.href = `/viewer/jobs/${j.id}`; a.textContent = j.id.slice(0, 8);
    const c0 = document.createElement('td'); c0.append(a);
    const c1 = document.createElement('td'); c1.textContent = j.status;
    const c2 = document.createElement('td'); c2.textContent = (j.created_at || '').replace('T', ' ').slice(0, 19);
    tr.append(c0, c1, c2); tb.append(tr);
  }
  const more = $('jobs-more');
  more.hidden = !page.next_cursor;
  more.onclick = () => listJobs(page.next_cursor).catch(fail);
  document.body.dataset.state = 'ready';
}

// Test and scripting hooks: project an input-unit point to client pixels, look at a point.
window.heightcut = {
  state,
  get camera() { return camera; },
  get pieces() { return pieces; },
  surfaceColors: () => Array.from(surfaceMeshes.original.geometry.getAttribute('color').array),
  project([x, y, z]) {
    const p = new THREE.Vector3(x, y, z).applyMatrix4(world.matrixWorld).project(camera);
    const rect = renderer.domElement.getBoundingClientRect();
    return { x: rect.left + (p.x + 1) / 2 * rect.width, y: rect.top + (1 - p.y) / 2 * rect.height, depth: p.z };
  },
  hit(clientX, clientY) { const p = hitAt(clientX, clientY); return p && [p.x, p.y, p.z]; },
  paintedFaces: (kind) => facesOf(state.painted[kind]),
  /** Script time (ms) of one brush move at each client point, as a drag through them with ``brush``. */
  timePaint(points, brush = 'no_seam') {
    setBrush(brush);
    state.lastHit = null;
    const ms = [];
    for (const [x, y] of points) {
      const t = performance.now();
      const p = hitAt(x, y);
      if (p) paintStroke(p); else state.lastHit = null;
      ms.push(performance.now() - t);
    }
    state.lastHit = null;
    setBrush('off');
    return ms;
  },
  lookAt([x, y, z], [nx, ny, nz], distance) {
    const p = new THREE.Vector3(x, y, z).applyMatrix4(world.matrixWorld);
    const n = toView([nx, ny, nz]);
    controls.target.copy(p);
    camera.position.copy(p).addScaledVector(n, distance * state.index.unit_to_m);
    controls.update(); render();
  },
  view([dx, dy, dz]) {
    frame();
    const r = camera.position.distanceTo(controls.target);
    camera.position.copy(controls.target).addScaledVector(toView([dx, dy, dz]), r);
    controls.update(); render();
  },
};

async function main() {
  const config = await (await fetch('/viewer/config.json')).json();
  if (config.auth && !sessionStorage.getItem(KEY)) await askKey('This server needs an API key. It is kept for this tab only.');
  const m = location.pathname.match(/^\/viewer\/jobs\/([^/]+)\/?$/);
  return m ? openJob(decodeURIComponent(m[1])) : listJobs();
}

main().catch((err) => { fail(err); document.body.dataset.state = 'error'; });
