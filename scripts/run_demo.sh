#!/usr/bin/env bash
# The README's first command: decompose, plan and query a chair on the embedded local store,
# print a summary, then start the whole system (all three services in one process) and show
# how to talk to it. SQ_DEMO_SERVE=0 stops after the summary.
set -euo pipefail
cd "$(dirname "$0")/.."
mesh=${1:-tests/data/mp-chair2.obj}
S=.venv/bin/sqgrasp
store=${SQ_STORE:-.sqgrasp/store}
http=${SQ_HTTP_PORT:-8080}
grpc=${SQ_GRPC_PORT:-50051}

echo "== 1. decompose $mesh (SDF 100^3 -> Marching Primitives -> refinement)"
$S decompose "$mesh" --store "$store"
echo "== 2. plan: sample grasps on every superquadric, validate on the mesh (spot gripper)"
$S plan "$mesh" --store "$store" --gripper spot
echo "== 3. query: the nearest valid grasps to a gripper 0.8 m in front of the chair"
$S query "$mesh" --store "$store" --gripper-pose "0.8 0 0.4 1 0 0 0" --k 5
[[ ${SQ_DEMO_SERVE:-1} == 0 ]] && exit 0

cat <<MSG

== 4. serving: REST on http://127.0.0.1:$http (docs at /docs), gRPC on 127.0.0.1:$grpc. In another shell:
  curl -s -F file=@$mesh -F scale=1 http://127.0.0.1:$http/v1/meshes            # -> {"meshId": ...}
  curl -s -X POST -H 'content-type: application/json' -d '{}' http://127.0.0.1:$http/v1/objects/<meshId>/grasps
  curl -s -H 'content-type: application/json' \\
       -d '{"gripperPose": {"position": {"x": 0.8, "z": 0.4}, "orientation": {"w": 1}}, "k": 3}' \\
       http://127.0.0.1:$http/v1/objects/<meshId>/grasps:nearest
  .venv/bin/sqgrasp robot --sim --object <meshId> --address 127.0.0.1:$grpc      # simulated Spot loop
  browser: http://127.0.0.1:$http/viewer?object=<meshId>                          # mesh, superquadrics, grasps
Ctrl-C stops the server.
MSG
exec $S serve --store "$store" --host 127.0.0.1 --http-port "$http" --grpc-port "$grpc"
