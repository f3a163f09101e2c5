// Runs the viewer's pure geometry helpers (static/geometry.mjs, an ES module) on inputs from
// stdin (JSON) and prints their outputs (JSON); tests/unit/viewer/test_viewer.py checks them
// against the Python geometry.
"use strict";
const { pathToFileURL } = require("node:url");

(async () => {
  const v = await import(pathToFileURL(process.argv[2]).href);
  const input = JSON.parse(require("fs").readFileSync(0, "utf8"));
  const out = {
    rotations: input.quaternions.map((q) => v.quatToMat3(q)),
    sqTriangles: input.superquadrics.map((sq) => Array.from(v.superquadricTriangles(sq, 8, 12))),
    gripper: Array.from(v.gripperSegments(input.grasp, 0.09, 0.09)),
    gripperVertices: v.GRIPPER_VERTICES,
    meshTriangles: Array.from(v.meshTriangles([0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1], [0, 1, 2, 0, 2, 3])),
    bounds: v.bounds([new Float32Array([1, 2, 3, -1, 5, 0])]),
    frame: v.frameBounds({ lo: [-1, -1, 0], hi: [1, 1, 2] }, 0.8, 1.5),
    eye: v.orbitEye([1, 2, 3], 2, Math.PI / 2, 0),
    nice: [0.14, 0.3, 0.07, 1.0, 7].map(v.niceLength),
    box: Array.from(v.boxSegments({ x: 1 }, { x: 2, y: 1, z: 1 })),
    colors: v.COLORS,
  };
  process.stdout.write(JSON.stringify(out));
})().catch((err) => { console.error(err); process.exit(1); });
