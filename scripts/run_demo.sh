#!/usr/bin/env bash
# The README's first command: decompose, plan and query a chair on the embedded local store,
# print a summary, then start the whole system (all three services in one process) and print
# commands to copy and paste, with the real mesh id and absolute paths. SQ_DEMO_SERVE=0 stops
# after the summary. The shared chairs are y-up files: they are uploaded with --up-axis y, so
# the object frame (and the viewer, and the simulated robot) has them upright, z up.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd -P)
mesh=$(realpath "${1:-tests/data/mp-chair2.obj}")
up=${SQ_DEMO_UP_AXIS:-y}
S=$root/.venv/bin/sqgrasp
store=$(realpath -m "${SQ_STORE:-.sqgrasp/store}")
http=${SQ_HTTP_PORT:-8080}
grpc=${SQ_GRPC_PORT:-50051}
# object_from_gripper: 0.6 m in front of the chair (+y: the side away from its backrest), at
# its mid-height, the gripper's approach axis (+x) turned to -y, facing it.
pose=${SQ_DEMO_POSE:-"0 0.6 0 0.7071068 0 0 -0.7071068"}

echo "== 1. decompose $mesh (up axis $up; SDF 100^3 -> Marching Primitives -> refinement)"
$S decompose "$mesh" --up-axis "$up" --store "$store"
echo "== 2. plan: sample grasps on every superquadric, validate on the mesh (spot gripper)"
$S plan "$mesh" --up-axis "$up" --store "$store" --gripper spot
echo "== 3. query: the nearest valid grasps to a gripper 0.6 m in front of the chair, facing it"
$S query "$mesh" --up-axis "$up" --store "$store" --gripper-pose "$pose" --k 5
[[ ${SQ_DEMO_SERVE:-1} == 0 ]] && exit 0

# The mesh id the server will know the chair by (stored above; this call only reads it).
id=$($S decompose "$mesh" --up-axis "$up" --store "$store" --json \
  | "$root/.venv/bin/python" -c 'import json, sys; print(json.load(sys.stdin)["mesh_id"])')
read -r px py pz qw qx qy qz <<<"$pose"
body="{\"gripperPose\": {\"position\": {\"x\": $px, \"y\": $py, \"z\": $pz}, \"orientation\": {\"w\": $qw, \"x\": $qx, \"y\": $qy, \"z\": $qz}}, \"k\": 3}"
base=http://127.0.0.1:$http

cat <<MSG

== 4. serving: REST on $base (docs at $base/docs), gRPC on 127.0.0.1:$grpc. In another shell:
curl -fsS -F file=@$mesh -F up_axis=$up $base/v1/meshes
curl -fsS -X POST -H 'content-type: application/json' -d '{}' $base/v1/objects/$id/grasps
curl -fsS -H 'content-type: application/json' -d '$body' $base/v1/objects/$id/grasps:nearest
$S robot --sim --object $id --address 127.0.0.1:$grpc
$S locate --example /tmp/sqgrasp-locate --object $id --store $store
curl -fsS -H 'content-type: application/json' -d @/tmp/sqgrasp-locate/request.json $base/v1/objects/$id:locate
$S robot --sim --camera --object $id --store $store --address 127.0.0.1:$grpc
browser: $base/viewer?object=$id
Ctrl-C stops the server.
MSG
exec $S serve --store "$store" --host 127.0.0.1 --http-port "$http" --grpc-port "$grpc"
