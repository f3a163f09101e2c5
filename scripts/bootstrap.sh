#!/usr/bin/env bash
# One-shot set-up of a fresh machine: .venv with the pinned packages, the project installed
# editable, the gRPC stubs built, the viewer's three.js installed from the npm registry
# (npm ci, package-lock.json) and copied into the package (nodejs and npm from Debian when
# missing); with --test also redis-server, openssl, chromium and chromium-driver (the viewer
# and /docs are tested in a real headless browser) from Debian.
# Idempotent: stamps of the lock files skip pip and npm when nothing changed.
set -euo pipefail
cd "$(dirname "$0")/.."

want_redis=0
for a in "$@"; do [[ $a == --test ]] && want_redis=1; done

if [[ $want_redis == 1 ]] && ! { command -v redis-server && command -v openssl && command -v node \
    && [[ -x /usr/bin/chromium && -x /usr/bin/chromedriver ]]; } >/dev/null 2>&1; then
  echo "bootstrap: installing redis-server, openssl, nodejs, chromium and chromium-driver (Debian; a few minutes)"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq && apt-get install -y -qq redis-server openssl nodejs chromium chromium-driver >/dev/null
fi
# libgomp: numba's OpenMP layer for the threaded MP kernels (core/_threads.py); optional,
# without it they run on one core, so a machine without apt rights still sets up.
if [[ $(ldconfig -p 2>/dev/null | grep -c 'libgomp\.so\.1') == 0 ]] && command -v apt-get >/dev/null 2>&1 && [[ $(id -u) == 0 ]]; then
  echo "bootstrap: installing libgomp1 (Debian)"
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libgomp1 >/dev/null 2>&1 \
    || { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libgomp1 >/dev/null; } || true
fi

# nodejs and npm: the viewer's three.js comes from the npm registry (Debian's nodejs has no
# npm; NodeSource's has it, so npm is only asked for when missing).
if ! command -v npm >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1 && [[ $(id -u) == 0 ]]; then
  echo "bootstrap: installing nodejs and npm (Debian; the viewer's three.js is an npm package)"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq && apt-get install -y -qq nodejs npm >/dev/null
fi

PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null 2>&1 || PY=python3
if [[ ! -x .venv/bin/python ]]; then
  echo "bootstrap: creating .venv with $($PY --version)"
  "$PY" -m venv .venv
fi

stamp=.venv/.bootstrap-stamp
# The checkout's path is in the stamp: a venv whose editable install points at another
# checkout (a shared .venv, a moved clone) is reinstalled, not silently run on that code.
want=$( (cat requirements.lock pyproject.toml; pwd -P) | sha256sum | cut -c1-16)
if [[ ! -f $stamp || $(cat "$stamp") != "$want" ]]; then
  echo "bootstrap: installing pinned packages (requirements.lock)"
  .venv/bin/python -m pip install -q --disable-pip-version-check --upgrade pip 2>&1 | grep -v -i warning || true
  .venv/bin/python -m pip install -q --disable-pip-version-check -r requirements.lock 2>&1 | grep -v -i 'warning: location' || true
  .venv/bin/python -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e . 2>&1 | grep -v -i 'warning: location' || true
  .venv/bin/python -c "import sqgrasp, trimesh, fcl, grpc, fastapi, torch" 
  echo "$want" >"$stamp"
fi
.venv/bin/python -m sqgrasp.protogen
# Compile the numba kernels now (a fresh checkout: 30-60 s), not inside the first timed call.
.venv/bin/python -m sqgrasp.core.warmup

# The viewer's three.js from the npm registry, copied into the package (stamped: an unchanged
# lock skips npm, so an offline rerun works).
scripts/viewer_assets.sh
