// The viewer's geometry: pure functions (no DOM, no three.js) from the REST API's proto3 JSON
// to flat xyz arrays in the object frame (metres, z up). viewer.js hands them to three.js;
// tests/unit/viewer/viewer_check.js runs them under node against the Python geometry.

/** Row-major 3x3 rotation of a unit quaternion {w, x, y, z} (missing fields are 0, as in proto3 JSON). */
export function quatToMat3(q) {
  const w = q.w || 0, x = q.x || 0, y = q.y || 0, z = q.z || 0;
  return [
    1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
    2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
    2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
  ];
}

/** p (3) mapped by a {position, orientation} pose. */
export function applyPose(pose, p) {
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
export function superquadricTriangles(sq, nEta, nOmega) {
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
export function meshTriangles(vertices, faces) {
  const out = new Float32Array(faces.length * 3);
  for (let k = 0; k < faces.length; k++) {
    const v = faces[k] * 3;
    out[3 * k] = vertices[v]; out[3 * k + 1] = vertices[v + 1]; out[3 * k + 2] = vertices[v + 2];
  }
  return out;
}

/** Vertices per gripper outline in gripperSegments (4 segments): picking maps a hit's vertex
 *  index to its grasp with it. */
export const GRIPPER_VERTICES = 8;

/** Line segments (flat, 6 per segment) of a parallel-jaw gripper at a grasp pose: grasp frame
 *  +x approach (palm at the origin), z the closing axis; fingers of length L at z = +-W/2. */
export function gripperSegments(pose, opening, fingerLength) {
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

/** Axis-aligned bounds {lo, hi} of flat xyz arrays. */
export function bounds(arrays) {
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
export function frameBounds(b, fovy, aspect) {
  const target = [0, 1, 2].map((d) => (b.lo[d] + b.hi[d]) / 2);
  const radius = Math.max(1e-3, 0.5 * Math.hypot(...[0, 1, 2].map((d) => b.hi[d] - b.lo[d])));
  const half = Math.min(fovy / 2, Math.atan(Math.tan(fovy / 2) * Math.min(1, aspect)));
  return { target, radius, dist: radius / Math.sin(half) / 0.9 };
}

/** Eye position at distance dist from target, at yaw (about z, from +x) and pitch (above the
 *  xy plane), radians: z is up. */
export function orbitEye(target, dist, yaw, pitch) {
  const cp = Math.cos(pitch);
  return [target[0] + dist * cp * Math.cos(yaw), target[1] + dist * cp * Math.sin(yaw),
    target[2] + dist * Math.sin(pitch)];
}

/** The longest 1-2-5 x 10^k length (m) not over maxMetres: the scale bar's length. */
export function niceLength(maxMetres) {
  const k = Math.floor(Math.log10(maxMetres)), base = Math.pow(10, k);
  for (const m of [5, 2, 1]) if (m * base <= maxMetres) return m * base;
  return base;
}

/** The 12 edges of an axis-aligned box {x, y, z} corners as line segments (flat, 6 per edge). */
export function boxSegments(lo, hi) {
  const v = (p, k) => (p && p[k]) || 0;  // proto3 JSON leaves zeros out
  const c = (i) => [v(i & 1 ? hi : lo, "x"), v(i & 2 ? hi : lo, "y"), v(i & 4 ? hi : lo, "z")];
  const out = [];
  for (let i = 0; i < 8; i++) {
    for (const bit of [1, 2, 4]) if (!(i & bit)) out.push(...c(i), ...c(i | bit));
  }
  return new Float32Array(out);
}

/** Flat arrays, joined. */
export function joined(parts) {
  const out = new Float32Array(parts.reduce((n, a) => n + a.length, 0));
  let o = 0;
  for (const a of parts) { out.set(a, o); o += a.length; }
  return out;
}

/** Each layer's 8-bit sRGB colour and opacity; the legend's swatches are the same colours. */
export const COLORS = {
  mesh: { rgb: [154, 164, 174], opacity: 1 },
  sqs: { rgb: [79, 163, 224], opacity: 0.45 },
  valid: { rgb: [51, 217, 77], opacity: 1 },
  invalid: { rgb: [230, 51, 42], opacity: 1 },
  liveGripper: { rgb: [255, 213, 79], opacity: 1 },
  liveNearest: { rgb: [64, 196, 255], opacity: 1 },
  uncovered: { rgb: [255, 64, 255], opacity: 1 },
  grid: { rgb: [58, 64, 72], opacity: 1 },
};

/** The axis triad's labels, colours and directions (object frame). */
export const AXES = [["x", "#ff5cad", [1, 0, 0]], ["y", "#ffe14d", [0, 1, 0]], ["z", "#5ce1ff", [0, 0, 1]]];
