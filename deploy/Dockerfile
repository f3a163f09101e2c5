# One image for every sqgrasp process (the three services and the worker); the compose
# file picks the command. Multi-stage: the builder installs the pinned packages and builds
# the gRPC stubs; the runtime stage copies the result and runs as a non-root user.
# Build from the repository root: docker build -f deploy/Dockerfile .

ARG PYTHON_IMAGE=python:3.11.13-slim-bookworm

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
# Generated code is built here, never copied from a checkout (it is git-ignored).
RUN PYTHONPATH=/app/services python -m sqgrasp.protogen \
 && pip install --no-deps --no-build-isolation -e . \
 && python -c "import sqgrasp.api.rest, superq.v1.grasp_planner_pb2_grpc"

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
