// SuperQ-GRASP viewer: an object's mesh, superquadrics and grasp candidates, in WebGL 1.
// Everything comes from the public REST API; frames are the object frame, metres, z up.
// The geometry helpers at the top are pure (no DOM) and are tested with node.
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

if (typeof module !== "undefined") {
  module.exports = { quatToMat3, applyPose, superquadricTriangles, meshTriangles, flatNormals, gripperSegments,
    perspective, lookAt, multiply, bounds };
}

// ---- the page ---------------------------------------------------------------------------

if (typeof document !== "undefined") {
  const SPOT = { opening: 0.09, fingerLength: 0.09 };  // the service's default gripper preset
  const $ = (id) => document.getElementById(id);
  const canvas = $("view"), statusLine = $("status");
  const gl = canvas.getContext("webgl", { antialias: true });
  const layers = { mesh: null, sqs: null, valid: null, invalid: null };
  const camera = { yaw: 0.8, pitch: 0.45, dist: 2.5, target: [0, 0, 0] };

  function say(text, isError) { statusLine.textContent = text; statusLine.className = isError ? "error" : ""; }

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
    gl.attachShader(prog, compile(gl.FRAGMENT_SHADER,
      "precision mediump float; varying vec3 vn; uniform vec4 color; uniform float lit;" +
      // two-sided light: polygon soups are not consistently wound
      "void main() { float d = abs(dot(normalize(vn), normalize(vec3(0.4, 0.3, 0.85))));" +
      "gl_FragColor = vec4(color.rgb * mix(1.0, 0.35 + 0.65 * d, lit), color.a); }"));
    gl.linkProgram(prog);
    gl.enable(gl.DEPTH_TEST);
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
    return { kind: gl.LINES, pos: buffer(seg), nrm: buffer(new Float32Array(seg.length)), count: seg.length / 3,
      color, lit: 0 };
  }

  function draw() {
    if (!gl) return;
    const w = canvas.clientWidth, h = canvas.clientHeight;
    if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
    gl.viewport(0, 0, w, h);
    gl.clearColor(0.11, 0.125, 0.14, 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    const t = camera.target, cp = Math.cos(camera.pitch);
    const eye = [t[0] + camera.dist * cp * Math.cos(camera.yaw), t[1] + camera.dist * cp * Math.sin(camera.yaw),
      t[2] + camera.dist * Math.sin(camera.pitch)];
    const mvp = multiply(perspective(0.8, w / Math.max(h, 1), camera.dist / 100, camera.dist * 10),
      lookAt(eye, t, [0, 0, 1]));
    gl.useProgram(prog);
    gl.uniformMatrix4fv(gl.getUniformLocation(prog, "mvp"), false, mvp);
    const order = [["mesh", "show-mesh"], ["valid", "show-valid"], ["invalid", "show-invalid"], ["sqs", "show-sqs"]];
    for (const [name, box] of order) {
      const layer = layers[name];
      if (!layer || !$(box).checked) continue;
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
  }

  async function call(method, path, body) {
    const headers = { "content-type": "application/json" };
    const token = $("token").value.trim();
    if (token) headers.authorization = "Bearer " + token;
    const res = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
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
      await new Promise((r) => setTimeout(r, 1000));
      job = (await call("GET", `/v1/jobs/${job.id}`)).data;
    }
  }

  async function load() {
    const id = $("object").value.trim();
    if (!/^mesh:sha256:[0-9a-f]{64}$/.test(id)) { say("an object id looks like mesh:sha256:<64 hex>", true); return; }
    history.replaceState(null, "", `?object=${encodeURIComponent(id)}`);
    try {
      say("loading the mesh ...");
      const g = (await call("GET", `/viewer/meshes/${id}/geometry`)).data;
      const meshTri = meshTriangles(g.vertices, g.faces);
      layers.mesh = triangleLayer(meshTri, [0.6, 0.64, 0.68, 1]);
      const b = bounds([meshTri]);
      camera.target = [0, 1, 2].map((d) => (b.lo[d] + b.hi[d]) / 2);
      camera.dist = 2.2 * Math.max(...[0, 1, 2].map((d) => b.hi[d] - b.lo[d]));
      draw();
      say("decomposing into superquadrics ...");
      let dec = await call("POST", `/v1/meshes/${id}/superquadrics`, {});
      if (dec.status === 202) {
        await untilDone(dec.data.job, "decomposition");
        dec = { data: { superquadrics: (await call("GET", `/v1/meshes/${id}/superquadrics`)).data } };
      }
      const sqs = dec.data.superquadrics.superquadrics || [];
      const sqTri = sqs.map((sq) => superquadricTriangles(sq, 16, 24));
      const all = new Float32Array(sqTri.reduce((n, a) => n + a.length, 0));
      let off = 0;
      for (const a of sqTri) { all.set(a, off); off += a.length; }
      layers.sqs = triangleLayer(all, [0.31, 0.64, 0.88, 0.45]);
      draw();
      say("planning grasps ...");
      let plan = await call("POST", `/v1/objects/${id}/grasps`, { includeCandidates: true });
      if (plan.status === 202) {
        await untilDone(plan.data.job, "grasp planning");
        plan = await call("POST", `/v1/objects/${id}/grasps`, { includeCandidates: true });
      }
      const cands = plan.data.candidates || [];
      const seg = (ok) => {
        const parts = cands.filter((c) => Boolean(c.valid) === ok)
          .map((c) => gripperSegments(c.pose || {}, SPOT.opening, SPOT.fingerLength));
        const outArr = new Float32Array(parts.reduce((n, a) => n + a.length, 0));
        let o = 0;
        for (const a of parts) { outArr.set(a, o); o += a.length; }
        return outArr;
      };
      layers.valid = lineLayer(seg(true), [0.33, 0.84, 0.41, 1]);
      layers.invalid = lineLayer(seg(false), [0.88, 0.35, 0.31, 1]);
      const s = plan.data.summary || {};
      say(`${g.faces.length / 3} faces shown${g.decimated ? ` (decimated from ${g.faces_in_mesh})` : ""}, ` +
        `${sqs.length} superquadrics, ${s.valid || 0} valid of ${s.candidates || 0} grasp candidates (Spot gripper)`);
      draw();
    } catch (err) {
      say(String(err.message || err), true);
    }
  }

  let drag = null;
  canvas.addEventListener("mousedown", (e) => { drag = [e.clientX, e.clientY]; });
  window.addEventListener("mouseup", () => { drag = null; });
  window.addEventListener("mousemove", (e) => {
    if (!drag) return;
    camera.yaw -= (e.clientX - drag[0]) * 0.01;
    camera.pitch = Math.max(-1.5, Math.min(1.5, camera.pitch + (e.clientY - drag[1]) * 0.01));
    drag = [e.clientX, e.clientY];
    draw();
  });
  canvas.addEventListener("wheel", (e) => { e.preventDefault(); camera.dist *= Math.exp(e.deltaY * 0.001); draw(); },
    { passive: false });
  window.addEventListener("resize", draw);
  for (const box of ["show-mesh", "show-sqs", "show-valid", "show-invalid"]) $(box).addEventListener("change", draw);
  $("load").addEventListener("click", load);
  $("token").value = sessionStorage.getItem("sqgrasp-token") || "";
  $("token").addEventListener("change", () => sessionStorage.setItem("sqgrasp-token", $("token").value));
  const fromUrl = new URLSearchParams(location.search).get("object");
  if (fromUrl) { $("object").value = fromUrl; load(); } else { draw(); }
}
