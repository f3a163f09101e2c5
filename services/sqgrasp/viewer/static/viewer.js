// SuperQ-GRASP viewer: an object's mesh, superquadrics and grasp candidates, and the gripper
// poses clients query with as they stream, drawn with three.js (WebGL; orbit controls, depth,
// picking). three.js comes from the npm registry at install (package-lock.json) and is served
// by this server from /viewer/vendor/ (the page's import map): nothing is fetched from
// elsewhere. Everything else comes from the public REST API; frames are the object frame,
// metres, z up. The page exposes its state as window.sqgraspViewer (read by the browser tests).
import * as THREE from "three";
import { OrbitControls } from "three/addons/OrbitControls.js";
import {
  AXES, COLORS, GRIPPER_VERTICES, applyPose, bounds, boxSegments, frameBounds, gripperSegments, joined,
  meshTriangles, niceLength, orbitEye, superquadricTriangles,
} from "./geometry.mjs";

const SPOT = { opening: 0.09, fingerLength: 0.09 };  // the service's default gripper preset
const FOVY = 0.8;  // vertical field of view, rad
const PICK_PX = 6;  // a grasp is picked when the pointer is within this many pixels of its outline
const $ = (id) => document.getElementById(id);
const canvas = $("view"), statusLine = $("status"), tooltip = $("tooltip");
// Each layer and the check box that shows it; renderOrder: later layers draw over equal-depth
// earlier ones (three's depth test is less-or-equal), so the live nearest grasps show over the
// valid grasps they are.
const LAYERS = {
  mesh: ["show-mesh", 0], valid: ["show-valid", 1], invalid: ["show-invalid", 1],
  liveNearest: ["show-live", 2], liveGripper: ["show-live", 3], uncovered: ["show-uncovered", 4],
  sqs: ["show-sqs", 5],
};
const layers = Object.fromEntries(Object.keys(LAYERS).map((k) => [k, null]));
let candidates = [];  // the plan's candidates: {pose, valid, reason, superquadricIndex}
// What the page shows, for people (the status line) and for tests (this object).
const state = { phase: "idle", objectId: null, faces: 0, superquadrics: 0, valid: 0, rejected: 0,
  surfaceCoverage: null, uncoveredParts: 0, gridCell: null,
  liveEvents: 0, liveSeq: 0, liveGripperPose: null, liveNearest: 0, error: null, draws: 0,
  renderer: `three.js r${THREE.REVISION}`, webgl2: null };

function say(text, isError) {
  statusLine.textContent = text; statusLine.className = isError ? "error" : "";
  if (isError) { state.phase = "error"; state.error = text; }
}

function colour(name) {
  const [r, g, b] = COLORS[name].rgb;
  return new THREE.Color().setRGB(r / 255, g / 255, b / 255, THREE.SRGBColorSpace);
}

// ---- the scene ----------------------------------------------------------------------------

let renderer = null;
try {
  // antialias off: lines keep the legend's exact colour; preserveDrawingBuffer: screenshots
  // (and the tests' pixel checks) read what was drawn.
  renderer = new THREE.WebGLRenderer({ canvas, antialias: false, preserveDrawingBuffer: true });
  renderer.setPixelRatio(window.devicePixelRatio);
  state.webgl2 = renderer.capabilities.isWebGL2;
} catch (err) {
  say(`This browser gives no WebGL context, which the viewer (three.js) needs: ${err.message || err}`, true);
}
const scene = new THREE.Scene();
scene.background = new THREE.Color().setRGB(29 / 255, 32 / 255, 36 / 255, THREE.SRGBColorSpace);
const camera = new THREE.PerspectiveCamera(THREE.MathUtils.radToDeg(FOVY), 1, 0.01, 100);
camera.up.set(0, 0, 1);  // the object frame is z up
camera.position.set(...orbitEye([0, 0, 0], 2.5, 1.15, 0.35));
scene.add(camera);
scene.add(new THREE.AmbientLight(0xffffff, 0.8));
// A head light (it moves with the camera), from above the eye: every side one looks at is lit.
const headlight = new THREE.DirectionalLight(0xffffff, 1.8);
headlight.position.set(0.3, 0.5, 0);
headlight.target.position.set(0, 0, -1);
camera.add(headlight, headlight.target);
let grid = null;
const controls = renderer ? new OrbitControls(camera, canvas) : null;
if (controls) controls.addEventListener("change", () => { tooltip.style.display = "none"; draw(); });
const raycaster = new THREE.Raycaster();

function setLayer(name, object) {
  const old = layers[name];
  if (old) { scene.remove(old); old.geometry.dispose(); old.material.dispose(); }
  layers[name] = object;
  if (object) { object.renderOrder = LAYERS[name][1]; scene.add(object); }
}

function surfaceLayer(tri, name) {
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", new THREE.BufferAttribute(tri, 3));
  g.computeVertexNormals();  // not indexed: one normal per triangle (flat shading)
  const c = COLORS[name], opaque = c.opacity >= 1;
  // DoubleSide: polygon soups are not consistently wound; translucent superquadrics do not
  // write depth, so they hide nothing behind them.
  return new THREE.Mesh(g, new THREE.MeshLambertMaterial({ color: colour(name), side: THREE.DoubleSide,
    transparent: !opaque, opacity: c.opacity, depthWrite: opaque }));
}

function lineLayer(seg, name) {
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", new THREE.BufferAttribute(seg, 3));
  return new THREE.LineSegments(g, new THREE.LineBasicMaterial({ color: colour(name) }));
}

function grippers(items) {
  return joined(items.map((c) => gripperSegments(c.pose || {}, SPOT.opening, SPOT.fingerLength)));
}

/** A layer of gripper outlines for candidates[indices]; picking reads the indices back. */
function graspLayer(indices, name) {
  const layer = lineLayer(grippers(indices.map((i) => candidates[i])), name);
  layer.userData.candidates = indices;
  return layer;
}

/** A floor grid under the object (its lowest z): cells of a round length, about a quarter of
 *  the object's radius. */
function setGrid(b, radius) {
  if (grid) { scene.remove(grid); grid.geometry.dispose(); grid.material.dispose(); }
  const cell = niceLength(radius / 2.5), cells = 2 * Math.ceil((1.6 * radius) / cell);
  const c = colour("grid");
  grid = new THREE.GridHelper(cell * cells, cells, c, c);
  grid.rotation.x = Math.PI / 2;  // GridHelper lies in its x-z plane; the floor is x-y here
  grid.position.set((b.lo[0] + b.hi[0]) / 2, (b.lo[1] + b.hi[1]) / 2, b.lo[2]);
  grid.renderOrder = -1;
  scene.add(grid);
  state.gridCell = cell;
}

function targetDistance() { return controls ? camera.position.distanceTo(controls.target) : 1; }

function drawTriad() {
  // The object frame's axes as the camera sees them: the rotation part of the view matrix
  // (column-major), x to the right and y up on screen.
  const v = camera.matrixWorldInverse.elements, parts = [];
  for (const [name, color, a] of AXES) {
    const x = v[0] * a[0] + v[4] * a[1] + v[8] * a[2];
    const y = v[1] * a[0] + v[5] * a[1] + v[9] * a[2];
    const ex = 30 * x, ey = -30 * y;
    parts.push(`<line x1="0" y1="0" x2="${ex.toFixed(1)}" y2="${ey.toFixed(1)}" stroke="${color}" stroke-width="3"/>` +
      `<text x="${(1.25 * ex).toFixed(1)}" y="${(1.25 * ey + 4).toFixed(1)}" fill="${color}" font-size="13" ` +
      `text-anchor="middle">${name}</text>`);
  }
  $("triad").innerHTML = parts.join("");
}

function drawScaleBar(h) {
  // Pixels per metre at the orbit target's depth: h / (2 d tan(fovy / 2)).
  const pxPerM = h / (2 * targetDistance() * Math.tan(FOVY / 2));
  const metres = niceLength(140 / pxPerM);
  $("scalebar-bar").style.width = `${Math.round(metres * pxPerM)}px`;
  $("scalebar-label").textContent = metres >= 1 ? `${metres} m` : `${Math.round(metres * 1000)} mm`;
  state.scaleBar = { metres, pixels: metres * pxPerM };
}

function draw() {
  if (!renderer) return;
  const w = canvas.clientWidth, h = Math.max(1, canvas.clientHeight);
  const size = renderer.getSize(new THREE.Vector2());
  if (size.x !== w || size.y !== h) renderer.setSize(w, h, false);  // false: CSS sizes the canvas
  const d = targetDistance();
  camera.aspect = w / h;
  camera.near = d / 100; camera.far = d * 100;  // depth precision where the object is
  camera.updateProjectionMatrix();
  for (const [name, [box]] of Object.entries(LAYERS)) if (layers[name]) layers[name].visible = $(box).checked;
  renderer.render(scene, camera);
  drawTriad();
  drawScaleBar(h);
  state.draws += 1;
}

/** Canvas pixel coordinates [x, y, ndc depth] of an object-frame point p (3). */
function toPixels(p) {
  const q = new THREE.Vector3(p[0], p[1], p[2]).project(camera);
  return [(q.x + 1) * canvas.clientWidth / 2, (1 - q.y) * canvas.clientHeight / 2, q.z];
}

// ---- the REST API -------------------------------------------------------------------------

function headers() {
  const h = { "content-type": "application/json" };
  const token = $("token").value.trim();
  if (token) h.authorization = "Bearer " + token;
  return h;
}

async function call(method, path, body) {
  const res = await fetch(path, { method, headers: headers(), body: body === undefined ? undefined : JSON.stringify(body) });
  const data = await res.json().catch(() => ({}));
  if (!res.ok && res.status !== 202) {
    const e = data.error || {};
    throw new Error(`${method} ${path}: ${res.status} ${e.code || ""} ${e.message || ""}`);
  }
  return { status: res.status, data };
}

async function untilDone(job, what) {
  for (;;) {
    if (job.state === "SUCCEEDED") return;
    if (job.state === "FAILED") throw new Error(`${what} failed: ${job.message || ""}`);
    say(`${what}: ${Math.round(100 * (job.progress || 0))}% ${job.message || ""}`);
    await new Promise((r) => setTimeout(r, 500));
    job = (await call("GET", `/v1/jobs/${job.id}`)).data;
  }
}

// ---- the live gripper: server-sent events read with fetch (so the token header goes along)

let liveAbort = null;
function onLive(ev) {
  state.liveEvents += 1;
  state.liveSeq = ev.seq || 0;
  state.liveGripperPose = ev.gripperPose;
  state.liveNearest = (ev.grasps || []).length;
  setLayer("liveGripper", lineLayer(grippers([{ pose: ev.gripperPose }]), "liveGripper"));
  setLayer("liveNearest", lineLayer(grippers(ev.grasps || []), "liveNearest"));
  const p = (ev.gripperPose || {}).position || {};
  const near = (ev.grasps || [])[0];
  $("live").textContent = `live gripper (query ${state.liveEvents}): ` +
    `${[p.x || 0, p.y || 0, p.z || 0].map((v) => v.toFixed(3)).join(" ")} m\n` +
    (near ? `nearest: SQ ${near.superquadricIndex || 0}, ${(near.translationDistance || 0).toFixed(3)} m, ` +
      `${((near.rotationDistance || 0) * 180 / Math.PI).toFixed(1)} deg` : "no valid grasp near");
  draw();
}

async function followLive(id) {
  if (liveAbort) liveAbort.abort();
  liveAbort = new AbortController();
  const signal = liveAbort.signal;
  for (;;) {
    try {
      const res = await fetch(`/viewer/objects/${id}/live`, { headers: headers(), signal });
      if (!res.ok) throw new Error(`live feed: ${res.status}`);
      const reader = res.body.getReader(), dec = new TextDecoder();
      let buf = "";
      state.liveConnected = true;
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        buf += dec.decode(value, { stream: true });
        let cut;
        while ((cut = buf.indexOf("\n\n")) >= 0) {
          const block = buf.slice(0, cut); buf = buf.slice(cut + 2);
          const data = block.split("\n").filter((l) => l.startsWith("data: ")).map((l) => l.slice(6)).join("\n");
          if (data) onLive(JSON.parse(data));
        }
      }
    } catch (err) {
      if (signal.aborted) return;
    }
    state.liveConnected = false;
    await new Promise((r) => setTimeout(r, 2000));  // the server went away: try again
  }
}

// ---- the tooltip: three.js picks the gripper outlines under the pointer ---------------------

/** The index (into candidates) of the shown grasp whose outline passes nearest the canvas
 *  pixel (x, y), within PICK_PX; null if none. */
function candidateAt(x, y) {
  const shown = ["valid", "invalid"].map((n) => layers[n]).filter((o) => o && o.visible);
  if (!shown.length || !renderer) return null;
  const w = canvas.clientWidth, h = Math.max(1, canvas.clientHeight);
  // The pick radius in metres at the orbit target's depth.
  raycaster.params.Line.threshold = PICK_PX * 2 * targetDistance() * Math.tan(FOVY / 2) / h;
  raycaster.setFromCamera(new THREE.Vector2(2 * x / w - 1, 1 - 2 * y / h), camera);
  let best = null, bestD = PICK_PX;
  for (const hit of raycaster.intersectObjects(shown, false)) {
    const q = toPixels(hit.point.toArray()), d = Math.hypot(q[0] - x, q[1] - y);
    if (d <= bestD) { bestD = d; best = hit.object.userData.candidates[Math.floor(hit.index / GRIPPER_VERTICES)]; }
  }
  return best;
}

function showTooltip(x, y) {
  const i = candidateAt(x, y);
  if (i === null) { tooltip.style.display = "none"; state.tooltip = null; return; }
  const c = candidates[i], p = (c.pose || {}).position || {};
  tooltip.textContent = `grasp ${i} on SQ ${c.superquadricIndex || 0}: ${c.valid ? "valid" : "rejected"}\n` +
    `reason: ${c.reason || (c.valid ? "ok" : "?")}\n` +
    `palm at ${[p.x || 0, p.y || 0, p.z || 0].map((v) => v.toFixed(3)).join(" ")} m`;
  tooltip.style.left = `${x + 14}px`; tooltip.style.top = `${y + 14}px`; tooltip.style.display = "block";
  state.tooltip = tooltip.textContent;
}

// ---- loading an object --------------------------------------------------------------------

async function load() {
  const id = $("object").value.trim();
  if (!/^mesh:sha256:[0-9a-f]{64}$/.test(id)) { say("an object id looks like mesh:sha256:<64 hex>", true); return; }
  if (!renderer) return;
  history.replaceState(null, "", `?object=${encodeURIComponent(id)}`);
  Object.assign(state, { phase: "loading", objectId: id, error: null });
  try {
    say("loading the mesh ...");
    const g = (await call("GET", `/viewer/meshes/${id}/geometry`)).data;
    const meshTri = meshTriangles(g.vertices, g.faces);
    setLayer("mesh", surfaceLayer(meshTri, "mesh"));
    state.faces = g.faces.length / 3;
    // Frame the object: the orbit target at its centre, the camera where its bounding sphere
    // fills the view, from the front-right and a little above.
    const b = bounds([meshTri]);
    const fit = frameBounds(b, FOVY, canvas.clientWidth / Math.max(1, canvas.clientHeight));
    controls.target.set(...fit.target);
    camera.position.set(...orbitEye(fit.target, fit.dist, 1.15, 0.35));
    controls.update();
    setGrid(b, fit.radius);
    draw();
    say("decomposing into superquadrics ...");
    let dec = await call("POST", `/v1/meshes/${id}/superquadrics`, {});
    if (dec.status === 202) {
      await untilDone(dec.data.job, "decomposition");
      dec = { data: { superquadrics: (await call("GET", `/v1/meshes/${id}/superquadrics`)).data } };
    }
    const sqs = dec.data.superquadrics.superquadrics || [];
    setLayer("sqs", surfaceLayer(joined(sqs.map((sq) => superquadricTriangles(sq, 16, 24))), "sqs"));
    state.superquadrics = sqs.length;
    const cov = dec.data.superquadrics.coverage || null;
    const parts = (cov && cov.uncoveredParts) || [];
    setLayer("uncovered", parts.length ? lineLayer(joined(parts.map((p) => boxSegments(p.lower, p.upper))), "uncovered") : null);
    state.surfaceCoverage = cov ? (cov.surface || 0) : null;
    state.uncoveredParts = parts.length;
    draw();
    say("planning grasps ...");
    let plan = await call("POST", `/v1/objects/${id}/grasps`, { includeCandidates: true });
    if (plan.status === 202) {
      await untilDone(plan.data.job, "grasp planning");
      plan = await call("POST", `/v1/objects/${id}/grasps`, { includeCandidates: true });
    }
    candidates = plan.data.candidates || [];
    const all = candidates.map((_, i) => i);
    setLayer("valid", graspLayer(all.filter((i) => candidates[i].valid), "valid"));
    setLayer("invalid", graspLayer(all.filter((i) => !candidates[i].valid), "invalid"));
    state.valid = candidates.filter((c) => c.valid).length;
    state.rejected = candidates.length - state.valid;
    const s = plan.data.summary || {};
    say(`${state.faces} faces shown${g.decimated ? ` (decimated from ${g.faces_in_mesh})` : ""}, ` +
      `${sqs.length} superquadrics` +
      (state.surfaceCoverage === null ? "" : ` covering ${(100 * state.surfaceCoverage).toFixed(1)}% of the surface` +
        (state.uncoveredParts ? ` (${state.uncoveredParts} uncovered parts boxed)` : "")) +
      `, ${s.valid || 0} valid of ${s.candidates || 0} grasp candidates (Spot gripper); ` +
      `floor grid ${Math.round(state.gridCell * 1000)} mm. Live: the gripper poses clients query this object with.`);
    state.phase = "ready";
    draw();
    followLive(id);
  } catch (err) {
    say(String(err.message || err), true);
  }
}

// ---- the page -----------------------------------------------------------------------------

// Orbit controls: left drag orbits, right drag pans, the wheel zooms. Hovering (no button
// held) picks a grasp for the tooltip.
canvas.addEventListener("pointermove", (e) => {
  if (e.buttons) return;
  const r = canvas.getBoundingClientRect();
  showTooltip(e.clientX - r.left, e.clientY - r.top);
});
canvas.addEventListener("pointerleave", () => { tooltip.style.display = "none"; });
window.addEventListener("resize", draw);
for (const [box] of Object.values(LAYERS)) $(box).addEventListener("change", draw);
$("load").addEventListener("click", load);
$("token").value = sessionStorage.getItem("sqgrasp-token") || "";
$("token").addEventListener("change", () => sessionStorage.setItem("sqgrasp-token", $("token").value));

// The test hook: the page's state, where a candidate's palm centre is drawn (pixels in the
// canvas), and the colours each layer is drawn with (8-bit sRGB).
window.sqgraspViewer = {
  state,
  colors: Object.fromEntries(Object.entries(COLORS).map(([k, c]) => [k, c.rgb.slice()])),
  candidatePixel(i) {
    const c = candidates[i];
    if (!c || !renderer) return null;
    const q = toPixels(applyPose(c.pose || {}, [0, 0, 0]));
    return { x: q[0], y: q[1], valid: Boolean(c.valid), reason: c.reason || "" };
  },
  redraw: draw,
};

const fromUrl = new URLSearchParams(location.search).get("object");
if (fromUrl) { $("object").value = fromUrl; load(); } else { draw(); }
