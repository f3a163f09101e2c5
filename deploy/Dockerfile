# One image for every sqgrasp process (the three services and the worker); the compose
# file picks the command. Multi-stage: the builder installs the pinned packages and builds
# the gRPC stubs; the runtime stage copies the result and runs as a non-root user.
# Build from the repository root: docker build -f deploy/Dockerfile .

ARG PYTHON_IMAGE=python:3.11.13-slim-bookworm
ARG NODE_IMAGE=node:20.20-bookworm-slim

# The viewer's three.js: npm ci from package-lock.json, copied into the package's static
# folder by the build script (as scripts/viewer_assets.sh does on a machine).
FROM ${NODE_IMAGE} AS viewer-assets
WORKDIR /app
COPY package.json package-lock.json ./
RUN npm ci --ignore-scripts --no-audit --no-fund
COPY scripts/build_viewer_assets.mjs ./scripts/
RUN npm run build

FROM ${PYTHON_IMAGE} AS builder
# Point this at a CPU-only torch index to keep the image small (the default wheel on Linux
# bundles CUDA libraries).
ARG PIP_EXTRA_INDEX_URL=""
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_EXTRA_INDEX_URL=${PIP_EXTRA_INDEX_URL}
RUN python -m venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH
WORKDIR /app
COPY requirements.lock ./
RUN pip install -r requirements.lock
COPY pyproject.toml README.md ./
COPY proto ./proto
COPY services/sqgrasp ./services/sqgrasp
COPY --from=viewer-assets /app/services/sqgrasp/viewer/static/vendor ./services/sqgrasp/viewer/static/vendor
# Generated code is built here, never copied from a checkout (it is git-ignored).
RUN PYTHONPATH=/app/services python -m sqgrasp.protogen \
 && pip install --no-deps --no-build-isolation -e . \
 && python -c "import sqgrasp.api.rest, superq.v1.grasp_planner_pb2_grpc" \
 && python -c "from sqgrasp.viewer.routes import STATIC, missing_assets; assert not missing_assets(STATIC)"

FROM ${PYTHON_IMAGE} AS runtime
ENV PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1 PATH=/opt/venv/bin:$PATH
# libgomp1: numba's OpenMP threading layer, for the threaded Marching Primitives kernels
# (core/_threads.py; without it they run on one core).
RUN apt-get update && apt-get install -y --no-install-recommends libgomp1 \
 && rm -rf /var/lib/apt/lists/* \
 && groupadd --system --gid 10001 sqgrasp \
 && useradd --system --uid 10001 --gid sqgrasp --home-dir /app --shell /usr/sbin/nologin sqgrasp
COPY --from=builder /opt/venv /opt/venv
COPY --from=builder --chown=root:root /app /app
WORKDIR /app
USER sqgrasp
# REST and gRPC of whichever service runs; the compose file sets SQ_HTTP_PORT/SQ_GRPC_PORT.
EXPOSE 8080 50051
ENV SQ_HOST=0.0.0.0 SQ_STORE=/tmp/sqgrasp-store
# /app is read-only for this user: numba's compiled-kernel cache (SDF, Marching Primitives)
# goes to a writable folder (a subfolder per source version, core/_numba_cache.py), so each
# container compiles once (30-60 s on 2 cores), not each process.
ENV NUMBA_CACHE_DIR=/tmp/numba-cache
STOPSIGNAL SIGTERM
CMD ["sqgrasp", "serve"]
