// Copies the viewer's third-party code from node_modules (installed by `npm ci` from
// package-lock.json) into the Python package, so that the server sends it from its own origin
// and a wheel ships it: services/sqgrasp/viewer/static/vendor/ (git-ignored, generated here).
// The files are ES modules used as they are (three.module.js imports ./three.core.js; the
// orbit controls import "three", which the page's import map resolves). manifest.json records
// the version and a sha256 of each file; the server checks the files are there.
// Run: npm ci && npm run build (scripts/bootstrap.sh does both).
import { createHash } from "node:crypto";
import { copyFileSync, mkdirSync, readFileSync, rmSync, writeFileSync } from "node:fs";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";

const root = join(dirname(fileURLToPath(import.meta.url)), "..");
const three = join(root, "node_modules", "three");
const out = join(root, "services", "sqgrasp", "viewer", "static", "vendor");

// [file in the three package, name in vendor/]
const FILES = [
  ["build/three.module.js", "three.module.js"],
  ["build/three.core.js", "three.core.js"],
  ["examples/jsm/controls/OrbitControls.js", "OrbitControls.js"],
  ["LICENSE", "three.LICENSE.txt"], // MIT: the notice travels with the copies
];

let pkg;
try {
  pkg = JSON.parse(readFileSync(join(three, "package.json"), "utf8"));
} catch {
  console.error("build_viewer_assets: node_modules/three is missing: run `npm ci` first");
  process.exit(1);
}
const lock = JSON.parse(readFileSync(join(root, "package-lock.json"), "utf8"));
const pinned = lock.packages["node_modules/three"].version;
if (pkg.version !== pinned) {
  console.error(`build_viewer_assets: node_modules has three ${pkg.version}, the lock pins ${pinned}: run \`npm ci\``);
  process.exit(1);
}

rmSync(out, { recursive: true, force: true }); // nothing stale from an older version
mkdirSync(out, { recursive: true });
const files = {};
for (const [from, to] of FILES) {
  copyFileSync(join(three, from), join(out, to));
  files[to] = createHash("sha256").update(readFileSync(join(out, to))).digest("hex");
}
const manifest = { package: "three", version: pkg.version, license: pkg.license, files };
writeFileSync(join(out, "manifest.json"), JSON.stringify(manifest, null, 2) + "\n");
console.log(`build_viewer_assets: three ${pkg.version} -> ${out} (${Object.keys(files).length} files)`);
