// Runs the viewer's pure helpers on inputs from stdin (JSON) and prints their outputs (JSON);
// tests/unit/viewer/test_viewer.py checks them against the Python geometry.
"use strict";
const v = require(process.argv[2]);
const input = JSON.parse(require("fs").readFileSync(0, "utf8"));
const out = {
  rotations: input.quaternions.map((q) => v.quatToMat3(q)),
  sqTriangles: input.superquadrics.map((sq) => Array.from(v.superquadricTriangles(sq, 8, 12))),
  gripper: Array.from(v.gripperSegments(input.grasp, 0.09, 0.09)),
  normals: Array.from(v.flatNormals(new Float32Array([0, 0, 0, 1, 0, 0, 0, 1, 0]))),
  meshTriangles: Array.from(v.meshTriangles([0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1], [0, 1, 2, 0, 2, 3])),
};
// Project the target and a point 1 m to the camera's right through perspective * lookAt.
const view = v.lookAt([3, 0, 0], [0, 0, 0], [0, 0, 1]);
const mvp = v.multiply(v.perspective(0.8, 1.5, 0.1, 100), view);
const project = (p) => {
  const c = [0, 1, 2, 3].map((r) => mvp[r] * p[0] + mvp[4 + r] * p[1] + mvp[8 + r] * p[2] + mvp[12 + r]);
  return [c[0] / c[3], c[1] / c[3], c[2] / c[3]];
};
out.projectTarget = project([0, 0, 0]);
out.projectUp = project([0, 0, 1]);
out.bounds = v.bounds([new Float32Array([1, 2, 3, -1, 5, 0])]);
process.stdout.write(JSON.stringify(out));
