// SuperQ-GRASP viewer: an object's mesh, superquadrics and grasp candidates, and the gripper
// poses clients query with as they stream, in WebGL 1 (no third-party code, nothing fetched
// from elsewhere). Everything comes from the public REST API; frames are the object frame,
// metres, z up. The geometry helpers at the top are pure (no DOM) and are tested with node;
// the page exposes its state as window.sqgraspViewer (read by the browser tests).
"use strict";

// ---- pure helpers -----------------------------------------------------------------------

/** Row-major 3x3 rotation of a unit quaternion {w, x, y, z} (missing fields are 0, as in proto3 JSON). */
function quatToMat3(q) {
  const w = q.w || 0, x = q.x || 0, y = q.y || 0, z = q.z || 0;
  return [
    1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
    2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
    2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
  ];
}

/** p (3) mapped by a {position, orientation} pose. */
function applyPose(pose, p) {
  const r = quatToMat3(pose.orientation || {}), t = pose.position || {};
  return [
    r[0] * p[0] + r[1] * p[1] + r[2] * p[2] + (t.x || 0),
    r[3] * p[0] + r[4] * p[1] + r[5] * p[2] + (t.y || 0),
    r[6] * p[0] + r[7] * p[1] + r[8] * p[2] + (t.z || 0),
  ];
}

function signedPow(b, e) { return Math.sign(b) * Math.pow(Math.abs(b), e); }

/** Triangles (flat Float32Array, 9 per triangle) of a superquadric surface in the object frame,
 *  by the spherical product (eta in [-pi/2, pi/2], omega in [-pi, pi]). */
function superquadricTriangles(sq, nEta, nOmega) {
  const e1 = sq.epsilon1 || 0.01, e2 = sq.epsilon2 || 0.01, s = sq.scale || {};
  const a = [s.x || 0, s.y || 0, s.z || 0], pose = sq.pose || {};
  const grid = [];
  for (let i = 0; i <= nEta; i++) {
    const eta = -Math.PI / 2 + Math.PI * i / nEta, row = [];
    for (let j = 0; j <= nOmega; j++) {
      const om = -Math.PI + 2 * Math.PI * j / nOmega;
      const ce = signedPow(Math.cos(eta), e1), se = signedPow(Math.sin(eta), e1);
      row.push(applyPose(pose, [a[0] * ce * signedPow(Math.cos(om), e2), a[1] * ce * signedPow(Math.sin(om), e2),
        a[2] * se]));
    }
    grid.push(row);
  }
  const out = [];
  for (let i = 0; i < nEta; i++) {
    for (let j = 0; j < nOmega; j++) {
      const p00 = grid[i][j], p01 = grid[i][j + 1], p10 = grid[i + 1][j], p11 = grid[i + 1][j + 1];
      out.push(...p00, ...p10, ...p11, ...p00, ...p11, ...p01);
    }
  }
  return new Float32Array(out);
}

/** Triangles of an indexed mesh (flat vertices, flat faces) as a flat Float32Array. */
function meshTriangles(vertices, faces) {
  const out = new Float32Array(faces.length * 3);
  for (let k = 0; k < faces.length; k++) {
    const v = faces[k] * 3;
    out[3 * k] = vertices[v]; out[3 * k + 1] = vertices[v + 1]; out[3 * k + 2] = vertices[v + 2];
  }
  return out;
}

/** Per-vertex normals (flat shading) of a flat triangle array. */
function flatNormals(tri) {
  const n = new Float32Array(tri.length);
  for (let k = 0; k < tri.length; k += 9) {
    const ux = tri[k + 3] - tri[k], uy = tri[k + 4] - tri[k + 1], uz = tri[k + 5] - tri[k + 2];
    const vx = tri[k + 6] - tri[k], vy = tri[k + 7] - tri[k + 1], vz = tri[k + 8] - tri[k + 2];
    let nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
    const len = Math.hypot(nx, ny, nz) || 1;
    nx /= len; ny /= len; nz /= len;
    for (let m = 0; m < 9; m += 3) { n[k + m] = nx; n[k + m + 1] = ny; n[k + m + 2] = nz; }
  }
  return n;
}

/** Line segments (flat, 6 per segment) of a parallel-jaw gripper at a grasp pose: grasp frame
 *  +x approach (palm at the origin), z the closing axis; fingers of length L at z = +-W/2. */
function gripperSegments(pose, opening, fingerLength) {
  const w = opening / 2, l = fingerLength;
  const local = [
    [[0, 0, -w], [0, 0, w]],            // palm
    [[0, 0, -w], [l, 0, -w]],           // finger
    [[0, 0, w], [l, 0, w]],             // finger
    [[0, 0, 0], [-0.6 * l, 0, 0]],      // wrist, back along -x
  ];
  const out = [];
  for (const [p, q] of local) out.push(...applyPose(pose, p), ...applyPose(pose, q));
  return new Float32Array(out);
}

/** Column-major 4x4 helpers for WebGL. */
function perspective(fovy, aspect, near, far) {
  const f = 1 / Math.tan(fovy / 2), nf = 1 / (near - far);
  return new Float32Array([f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1, 0, 0, 2 * far * near * nf, 0]);
}

function lookAt(eye, target, up) {
  let zx = eye[0] - target[0], zy = eye[1] - target[1], zz = eye[2] - target[2];
  let len = Math.hypot(zx, zy, zz) || 1; zx /= len; zy /= len; zz /= len;
  let xx = up[1] * zz - up[2] * zy, xy = up[2] * zx - up[0] * zz, xz = up[0] * zy - up[1] * zx;
  len = Math.hypot(xx, xy, xz) || 1; xx /= len; xy /= len; xz /= len;
  const yx = zy * xz - zz * xy, yy = zz * xx - zx * xz, yz = zx * xy - zy * xx;
  return new Float32Array([
    xx, yx, zx, 0, xy, yy, zy, 0, xz, yz, zz, 0,
    -(xx * eye[0] + xy * eye[1] + xz * eye[2]), -(yx * eye[0] + yy * eye[1] + yz * eye[2]),
    -(zx * eye[0] + zy * eye[1] + zz * eye[2]), 1,
  ]);
}

function multiply(a, b) {
  const out = new Float32Array(16);
  for (let c = 0; c < 4; c++) {
    for (let r = 0; r < 4; r++) {
      let s = 0;
      for (let k = 0; k < 4; k++) s += a[k * 4 + r] * b[c * 4 + k];
      out[c * 4 + r] = s;
    }
  }
  return out;
}

/** Axis-aligned bounds {lo, hi} of flat xyz arrays. */
function bounds(arrays) {
  const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  for (const a of arrays) {
    for (let k = 0; k < a.length; k += 3) {
      for (let d = 0; d < 3; d++) { lo[d] = Math.min(lo[d], a[k + d]); hi[d] = Math.max(hi[d], a[k + d]); }
    }
  }
  return { lo, hi };
}

/** Camera target and distance that fit bounds {lo, hi} in a view of vertical field fovy (rad):
 *  the bounding sphere fills ~90% of the smaller side. */
function frameBounds(b, fovy, aspect) {
  const target = [0, 1, 2].map((d) => (b.lo[d] + b.hi[d]) / 2);
  const radius = Math.max(1e-3, 0.5 * Math.hypot(...[0, 1, 2].map((d) => b.hi[d] - b.lo[d])));
  const half = Math.min(fovy / 2, Math.atan(Math.tan(fovy / 2) * Math.min(1, aspect)));
  return { target, dist: radius / Math.sin(half) / 0.9 };
}

/** The longest 1-2-5 x 10^k length (m) not over maxMetres: the scale bar's length. */
function niceLength(maxMetres) {
  const k = Math.floor(Math.log10(maxMetres)), base = Math.pow(10, k);
  for (const m of [5, 2, 1]) if (m * base <= maxMetres) return m * base;
  return base;
}

/** Pixel coordinates [x, y, depth] of point p through a column-major mvp, for a w x h canvas. */
function projectToPixels(mvp, p, w, h) {
  const c = [0, 1, 2, 3].map((r) => mvp[r] * p[0] + mvp[4 + r] * p[1] + mvp[8 + r] * p[2] + mvp[12 + r]);
  return [(c[0] / c[3] + 1) * w / 2, (1 - c[1] / c[3]) * h / 2, c[2] / c[3]];
}

// The 12 edges of an axis-aligned box as line segments (x, y, z per end point).
function boxSegments(lo, hi) {
  const v = (p, k) => (p && p[k]) || 0;  // proto3 JSON leaves zeros out
  const c = (i) => [v(i & 1 ? hi : lo, "x"), v(i & 2 ? hi : lo, "y"), v(i & 4 ? hi : lo, "z")];
  const out = [];
  for (let i = 0; i < 8; i++) {
    for (const bit of [1, 2, 4]) if (!(i & bit)) out.push(...c(i), ...c(i | bit));
  }
  return new Float32Array(out);
}

/** Flat segments of one array per item, joined. */
function joined(parts) {
  const out = new Float32Array(parts.reduce((n, a) => n + a.length, 0));
  let o = 0;
  for (const a of parts) { out.set(a, o); o += a.length; }
  return out;
}

const COLORS = {  // RGBA 0..1; the legend's swatches are the same 8-bit colours
  mesh: [154 / 255, 164 / 255, 174 / 255, 1],
  sqs: [79 / 255, 163 / 255, 224 / 255, 0.45],
  valid: [51 / 255, 217 / 255, 77 / 255, 1],
  invalid: [230 / 255, 51 / 255, 42 / 255, 1],
  liveGripper: [255 / 255, 213 / 255, 79 / 255, 1],
  liveNearest: [64 / 255, 196 / 255, 255 / 255, 1],
  uncovered: [255 / 255, 64 / 255, 255 / 255, 1],
};
const AXES = [["x", "#ff5cad", [1, 0, 0]], ["y", "#ffe14d", [0, 1, 0]], ["z", "#5ce1ff", [0, 0, 1]]];

if (typeof module !== "undefined") {
  module.exports = { quatToMat3, applyPose, superquadricTriangles, meshTriangles, flatNormals, gripperSegments,
    perspective, lookAt, multiply, bounds, frameBounds, niceLength, projectToPixels, joined, COLORS };
}

// ---- the page ---------------------------------------------------------------------------

if (typeof document !== "undefined") {
  const SPOT = { opening: 0.09, fingerLength: 0.09 };  // the service's default gripper preset
  const FOVY = 0.8;
  const $ = (id) => document.getElementById(id);
  const canvas = $("view"), statusLine = $("status"), tooltip = $("tooltip");
  // preserveDrawingBuffer: screenshots (and the tests' pixel checks) read what was drawn.
  const gl = canvas.getContext("webgl", { antialias: false, preserveDrawingBuffer: true });
  const layers = { mesh: null, sqs: null, valid: null, invalid: null, liveGripper: null, liveNearest: null,
    uncovered: null };
  const camera = { yaw: 1.15, pitch: 0.35, dist: 2.5, target: [0, 0, 0] };
  let candidates = [];  // the plan's candidates: {pose, valid, reason, superquadricIndex}
  let lastMvp = null;
  // What the page shows, for people (the status line) and for tests (this object).
  const state = { phase: "idle", objectId: null, faces: 0, superquadrics: 0, valid: 0, rejected: 0,
    surfaceCoverage: null, uncoveredParts: 0,
    liveEvents: 0, liveSeq: 0, liveGripperPose: null, liveNearest: 0, error: null, draws: 0 };

  function say(text, isError) {
    statusLine.textContent = text; statusLine.className = isError ? "error" : "";
    if (isError) { state.phase = "error"; state.error = text; }
  }

  function compile(type, src) {
    const s = gl.createShader(type);
    gl.shaderSource(s, src);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
    return s;
  }

  let prog = null;
  if (!gl) {
    say("This browser has no WebGL.", true);
  } else {
    prog = gl.createProgram();
    gl.attachShader(prog, compile(gl.VERTEX_SHADER,
      "attribute vec3 p; attribute vec3 n; uniform mat4 mvp; varying vec3 vn;" +
      "void main() { vn = n; gl_Position = mvp * vec4(p, 1.0); }"));
    // Unlit layers (lines) take their colour as it is: their normals are not used, so a zero
    // normal can never turn the colour into NaN (which drew every grasp black).
    gl.attachShader(prog, compile(gl.FRAGMENT_SHADER,
      "precision mediump float; varying vec3 vn; uniform vec4 color; uniform float lit;" +
      "void main() { if (lit < 0.5) { gl_FragColor = color; return; }" +
      // two-sided light: polygon soups are not consistently wound
      " float d = abs(dot(normalize(vn), normalize(vec3(0.4, 0.3, 0.85))));" +
      " gl_FragColor = vec4(color.rgb * (0.35 + 0.65 * d), color.a); }"));
    gl.linkProgram(prog);
    gl.enable(gl.DEPTH_TEST);
    gl.depthFunc(gl.LEQUAL);  // a later layer (the live grasps) draws over an equal-depth one
    gl.enable(gl.BLEND);
    gl.blendFunc(gl.SRC_ALPHA, gl.ONE_MINUS_SRC_ALPHA);
  }

  function buffer(data) {
    const b = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, b);
    gl.bufferData(gl.ARRAY_BUFFER, data, gl.STATIC_DRAW);
    return b;
  }

  function triangleLayer(tri, color) {
    return { kind: gl.TRIANGLES, pos: buffer(tri), nrm: buffer(flatNormals(tri)), count: tri.length / 3, color, lit: 1 };
  }

  function lineLayer(seg, color) {
    const nrm = new Float32Array(seg.length);
    for (let k = 2; k < nrm.length; k += 3) nrm[k] = 1;  // unused by the shader; finite anyway
    return { kind: gl.LINES, pos: buffer(seg), nrm: buffer(nrm), count: seg.length / 3, color, lit: 0 };
  }

  function eyeOf() {
    const t = camera.target, cp = Math.cos(camera.pitch);
    return [t[0] + camera.dist * cp * Math.cos(camera.yaw), t[1] + camera.dist * cp * Math.sin(camera.yaw),
      t[2] + camera.dist * Math.sin(camera.pitch)];
  }

  function drawTriad(view) {
    // The object frame's axes as the camera sees them (rotation part of the view matrix).
    const parts = [];
    for (const [name, color, a] of AXES) {
      const x = view[0] * a[0] + view[4] * a[1] + view[8] * a[2];
      const y = view[1] * a[0] + view[5] * a[1] + view[9] * a[2];
      const ex = 30 * x, ey = -30 * y;
      parts.push(`<line x1="0" y1="0" x2="${ex.toFixed(1)}" y2="${ey.toFixed(1)}" stroke="${color}" stroke-width="3"/>` +
        `<text x="${(1.25 * ex).toFixed(1)}" y="${(1.25 * ey + 4).toFixed(1)}" fill="${color}" font-size="13" ` +
        `text-anchor="middle">${name}</text>`);
    }
    $("triad").innerHTML = parts.join("");
  }

  function drawScaleBar(w, h) {
    // Pixels per metre at the target's depth: h / (2 d tan(fovy / 2)).
    const pxPerM = h / (2 * camera.dist * Math.tan(FOVY / 2));
    const metres = niceLength(140 / pxPerM);
    $("scalebar-bar").style.width = `${Math.round(metres * pxPerM)}px`;
    $("scalebar-label").textContent = metres >= 1 ? `${metres} m` : `${Math.round(metres * 1000)} mm`;
    state.scaleBar = { metres, pixels: metres * pxPerM };
  }

  function draw() {
    if (!gl) return;
    const w = canvas.clientWidth, h = canvas.clientHeight;
    if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
    gl.viewport(0, 0, w, h);
    gl.clearColor(0.11, 0.125, 0.14, 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    const view = lookAt(eyeOf(), camera.target, [0, 0, 1]);
    const mvp = multiply(perspective(FOVY, w / Math.max(h, 1), camera.dist / 100, camera.dist * 10), view);
    lastMvp = mvp;
    gl.useProgram(prog);
    gl.uniformMatrix4fv(gl.getUniformLocation(prog, "mvp"), false, mvp);
    const order = [["mesh", "show-mesh"], ["valid", "show-valid"], ["invalid", "show-invalid"],
      ["liveNearest", "show-live"], ["liveGripper", "show-live"], ["uncovered", "show-uncovered"],
      ["sqs", "show-sqs"]];
    for (const [name, box] of order) {
      const layer = layers[name];
      if (!layer || !$(box).checked || layer.count === 0) continue;
      gl.depthMask(layer.color[3] >= 1);  // translucent superquadrics do not hide what is behind
      gl.uniform4fv(gl.getUniformLocation(prog, "color"), layer.color);
      gl.uniform1f(gl.getUniformLocation(prog, "lit"), layer.lit);
      for (const [attr, buf] of [["p", layer.pos], ["n", layer.nrm]]) {
        const loc = gl.getAttribLocation(prog, attr);
        gl.bindBuffer(gl.ARRAY_BUFFER, buf);
        gl.enableVertexAttribArray(loc);
        gl.vertexAttribPointer(loc, 3, gl.FLOAT, false, 0, 0);
      }
      gl.drawArrays(layer.kind, 0, layer.count);
    }
    gl.depthMask(true);
    drawTriad(view);
    drawScaleBar(w, h);
    state.draws += 1;
  }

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

  function grippers(items) {
    return joined(items.map((c) => gripperSegments(c.pose || {}, SPOT.opening, SPOT.fingerLength)));
  }

  // ---- the live gripper: server-sent events read with fetch (so the token header goes along)
  let liveAbort = null;
  function onLive(ev) {
    state.liveEvents += 1;
    state.liveSeq = ev.seq || 0;
    state.liveGripperPose = ev.gripperPose;
    state.liveNearest = (ev.grasps || []).length;
    layers.liveGripper = lineLayer(grippers([{ pose: ev.gripperPose }]), COLORS.liveGripper);
    layers.liveNearest = lineLayer(grippers(ev.grasps || []), COLORS.liveNearest);
    const p = (ev.gripperPose || {}).position || {};
    const near = (ev.grasps || [])[0];
    $("live").textContent = `live gripper (query ${state.liveEvents}): ` +
      `${[p.x || 0, p.y || 0, p.z || 0].map((v) => v.toFixed(3)).join(" ")} m\n` +
      (near ? `nearest: SQ ${near.superquadricIndex}, ${near.translationDistance.toFixed(3)} m, ` +
        `${(near.rotationDistance * 180 / Math.PI).toFixed(1)} deg` : "no valid grasp near");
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

  // ---- the tooltip: the candidate whose palm centre is nearest the pointer (within 10 px)
  function candidateAt(x, y) {
    if (!lastMvp) return null;
    const showValid = $("show-valid").checked, showInvalid = $("show-invalid").checked;
    let best = null, bestD = 10;
    candidates.forEach((c, i) => {
      if ((c.valid && !showValid) || (!c.valid && !showInvalid)) return;
      const q = projectToPixels(lastMvp, applyPose(c.pose || {}, [0, 0, 0]), canvas.clientWidth, canvas.clientHeight);
      const d = Math.hypot(q[0] - x, q[1] - y);
      if (d < bestD && q[2] < 1) { best = i; bestD = d; }
    });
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

  async function load() {
    const id = $("object").value.trim();
    if (!/^mesh:sha256:[0-9a-f]{64}$/.test(id)) { say("an object id looks like mesh:sha256:<64 hex>", true); return; }
    history.replaceState(null, "", `?object=${encodeURIComponent(id)}`);
    Object.assign(state, { phase: "loading", objectId: id, error: null });
    try {
      say("loading the mesh ...");
      const g = (await call("GET", `/viewer/meshes/${id}/geometry`)).data;
      const meshTri = meshTriangles(g.vertices, g.faces);
      layers.mesh = triangleLayer(meshTri, COLORS.mesh);
      state.faces = g.faces.length / 3;
      const fit = frameBounds(bounds([meshTri]), FOVY, canvas.clientWidth / Math.max(1, canvas.clientHeight));
      camera.target = fit.target; camera.dist = fit.dist;
      draw();
      say("decomposing into superquadrics ...");
      let dec = await call("POST", `/v1/meshes/${id}/superquadrics`, {});
      if (dec.status === 202) {
        await untilDone(dec.data.job, "decomposition");
        dec = { data: { superquadrics: (await call("GET", `/v1/meshes/${id}/superquadrics`)).data } };
      }
      const sqs = dec.data.superquadrics.superquadrics || [];
      layers.sqs = triangleLayer(joined(sqs.map((sq) => superquadricTriangles(sq, 16, 24))), COLORS.sqs);
      state.superquadrics = sqs.length;
      const cov = dec.data.superquadrics.coverage || null;
      const parts = (cov && cov.uncoveredParts) || [];
      layers.uncovered = parts.length ? lineLayer(joined(parts.map((p) => boxSegments(p.lower, p.upper))), COLORS.uncovered) : null;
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
      layers.valid = lineLayer(grippers(candidates.filter((c) => c.valid)), COLORS.valid);
      layers.invalid = lineLayer(grippers(candidates.filter((c) => !c.valid)), COLORS.invalid);
      state.valid = candidates.filter((c) => c.valid).length;
      state.rejected = candidates.length - state.valid;
      const s = plan.data.summary || {};
      say(`${state.faces} faces shown${g.decimated ? ` (decimated from ${g.faces_in_mesh})` : ""}, ` +
        `${sqs.length} superquadrics` +
        (state.surfaceCoverage === null ? "" : ` covering ${(100 * state.surfaceCoverage).toFixed(1)}% of the surface` +
          (state.uncoveredParts ? ` (${state.uncoveredParts} uncovered parts boxed)` : "")) +
        `, ${s.valid || 0} valid of ${s.candidates || 0} grasp candidates (Spot gripper). ` +
        "Live: the gripper poses clients query this object with.");
      state.phase = "ready";
      draw();
      followLive(id);
    } catch (err) {
      say(String(err.message || err), true);
    }
  }

  let drag = null;
  canvas.addEventListener("mousedown", (e) => { drag = [e.clientX, e.clientY]; tooltip.style.display = "none"; });
  window.addEventListener("mouseup", () => { drag = null; });
  window.addEventListener("mousemove", (e) => {
    if (!drag) {
      const r = canvas.getBoundingClientRect();
      if (e.clientX >= r.left && e.clientX <= r.right && e.clientY >= r.top && e.clientY <= r.bottom) {
        showTooltip(e.clientX - r.left, e.clientY - r.top);
      }
      return;
    }
    camera.yaw -= (e.clientX - drag[0]) * 0.01;
    camera.pitch = Math.max(-1.5, Math.min(1.5, camera.pitch + (e.clientY - drag[1]) * 0.01));
    drag = [e.clientX, e.clientY];
    draw();
  });
  canvas.addEventListener("wheel", (e) => { e.preventDefault(); camera.dist *= Math.exp(e.deltaY * 0.001); draw(); },
    { passive: false });
  window.addEventListener("resize", draw);
  for (const box of ["show-mesh", "show-sqs", "show-valid", "show-invalid", "show-live", "show-uncovered"]) $(box).addEventListener("change", draw);
  $("load").addEventListener("click", load);
  $("token").value = sessionStorage.getItem("sqgrasp-token") || "";
  $("token").addEventListener("change", () => sessionStorage.setItem("sqgrasp-token", $("token").value));

  // The test hook: the page's state, where a candidate is drawn (pixels in the canvas), and
  // the colours each layer is drawn with (0..255).
  window.sqgraspViewer = {
    state,
    colors: Object.fromEntries(Object.entries(COLORS).map(([k, c]) => [k, c.slice(0, 3).map((v) => Math.round(v * 255))])),
    candidatePixel(i) {
      const c = candidates[i];
      if (!c || !lastMvp) return null;
      const q = projectToPixels(lastMvp, applyPose(c.pose || {}, [0, 0, 0]), canvas.clientWidth, canvas.clientHeight);
      return { x: q[0], y: q[1], valid: Boolean(c.valid), reason: c.reason || "" };
    },
    redraw: draw,
  };

  const fromUrl = new URLSearchParams(location.search).get("object");
  if (fromUrl) { $("object").value = fromUrl; load(); } else { draw(); }
}
