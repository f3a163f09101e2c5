#!/usr/bin/env bash
# The viewer's third-party code: `npm ci` installs exactly package-lock.json (three.js; with
# --ignore-scripts, as it needs no install step), `npm run build` copies it into
# services/sqgrasp/viewer/static/vendor/ (git-ignored; package data, so a wheel ships it),
# from where the server sends it on its own origin. scripts/bootstrap.sh runs this.
# Idempotent: skipped when the lock and the build script are unchanged and the copy is there,
# so a rerun needs no network.
set -euo pipefail
cd "$(dirname "$0")/.."

vendor=services/sqgrasp/viewer/static/vendor
stamp=node_modules/.sqgrasp-viewer-stamp
want=$(cat package-lock.json scripts/build_viewer_assets.mjs | sha256sum | cut -c1-16)
if [[ -f $vendor/manifest.json && -f $stamp && $(cat "$stamp") == "$want" ]]; then
  exit 0
fi
if ! command -v npm >/dev/null 2>&1; then
  echo "viewer_assets: npm is not installed (Debian: apt-get install nodejs npm; scripts/bootstrap.sh" \
    "does it as root); without it the viewer page says three.js is missing, the APIs still work" >&2
  exit 0
fi
echo "viewer_assets: installing three.js (npm ci from package-lock.json) into $vendor"
npm ci --ignore-scripts --no-audit --no-fund --loglevel=error >/dev/null
npm run --silent build
echo "$want" >"$stamp"
