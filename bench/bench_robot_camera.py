"""The simulated robot loop driven by hand-camera images (``sqgrasp robot --sim --camera``),
over seeded trials: does the hand reach the TRUE object's grasp?

Each trial stands the object at a seeded random pose on the ground ahead (0.95-1.15 m, up to
0.1 m aside, any heading) that the client is not told; the hand at its look pose takes a
rendered frame (another light than the references'), the service's Locate gives the pose,
the nearest-grasp stream uses it, and the simulated arm executes the chosen grasp. A trial
succeeds when the hand at close is within 1 cm and 3 deg of the chosen grasp placed on the
true object (``true_grasp_error_*``). Runs in one process: an Engine on a temporary store,
its real gRPC server on a free port and the robot client over a real channel.

Baseline in the same run: the loop given the true pose (``--world-from-object``, what the
client had to be told before Locate), i.e. the arm's own error.

Run: ``.venv/bin/python bench/bench_robot_camera.py [--trials 20] [--objects box_chair chair2]
[--depth]`` (about 1 min per trial on a loaded 2-core machine, less idle).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from sqgrasp.api.grpc_server import create_server, stop_server
from sqgrasp.core.errors import FailedPrecondition
from sqgrasp.core.mesh_io import mesh_to_bytes
from sqgrasp.core.shapes import box_chair
from sqgrasp.engine import create_engine
from sqgrasp.robot.camera import SimulatedHandCamera, look_hand_pose
from sqgrasp.robot.cli import random_object_pose
from sqgrasp.robot.client import GraspPlannerClient
from sqgrasp.robot.connection import ConnectionConfig
from sqgrasp.robot.loop import LoopConfig, run_camera_sim_loop, run_sim_loop
from sqgrasp.robot.sim import SimulatedArm, spot_standing_body
from sqgrasp.settings import Settings

DATA = Path(__file__).resolve().parents[1] / "tests" / "data"


def uploads() -> dict[str, tuple[bytes, str, str]]:
    """name -> (file bytes, format, up axis)."""
    return {
        "box_chair": (mesh_to_bytes(box_chair(), "ply"), "ply", "z"),
        "chair2": ((DATA / "mp-chair2.obj").read_bytes(), "obj", "y"),
        "chair6": ((DATA / "mp-chair6.obj").read_bytes(), "obj", "y"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--objects", nargs="*", default=["box_chair", "chair2"])
    ap.add_argument("--depth", action="store_true", help="send the depth image too")
    args = ap.parse_args()
    print(f"cores {os.cpu_count()}, load {os.getloadavg()[0]:.1f}, depth {args.depth}")
    with tempfile.TemporaryDirectory() as tmp:
        engine = create_engine(Settings(store=tmp))
        server, port = create_server(engine, "127.0.0.1:0")
        # Planning an object's grasps took over 300 s at load 5-9 on the shared 2 cores (the
        # first run of 2026-12-24 ended DEADLINE_EXCEEDED): the deadline is the bench's, wide.
        config = ConnectionConfig(address=f"127.0.0.1:{port}", timeout_s=1800)
        try:
            with GraspPlannerClient(config=config) as client:
                for name in args.objects:
                    data, fmt, up = uploads()[name]
                    rec = engine.upload_mesh(data, fmt, 1.0, up_axis=up)
                    object_id = client.ensure_object(rec.mesh_id)
                    mesh = engine.load_mesh(object_id)
                    t0 = time.perf_counter()
                    engine.references(object_id)
                    print(f"{name}: references made in {time.perf_counter() - t0:.1f} s")
                    run_trials(client, object_id, mesh, args)
        finally:
            stop_server(server, grace=0.5)
            engine.close()


def run_trials(client: GraspPlannerClient, object_id: str, mesh, args) -> None:
    ok, rows = 0, []
    for seed in range(args.trials):
        body = spot_standing_body()
        truth = random_object_pose(mesh.bounds[0], mesh.bounds[1], body, 0.0, seed)
        camera = SimulatedHandCamera(mesh, truth, depth=args.depth)
        sim = SimulatedArm(look_hand_pose(body), world_from_body=body)
        try:
            with client.stream(object_id) as stream:
                rep = run_camera_sim_loop(client, object_id, stream, sim, camera, LoopConfig())
            with client.stream(object_id) as stream:
                base = run_sim_loop(
                    stream, SimulatedArm(look_hand_pose(body), world_from_body=body), truth
                )
        except FailedPrecondition as err:
            print(f"  seed {seed:2d}: FAILED {str(err)[:150]}")
            rows.append((np.inf, np.inf))
            continue
        good = rep.true_grasp_error_m <= 0.01 and rep.true_grasp_error_deg <= 3.0
        ok += good
        rows.append((rep.true_grasp_error_m, rep.true_grasp_error_deg))
        print(
            f"  seed {seed:2d}: pose {1e3 * rep.pose_error_m:5.1f} mm {rep.pose_error_deg:5.2f} deg;"
            f" hand vs true grasp {1e3 * rep.true_grasp_error_m:5.1f} mm "
            f"{rep.true_grasp_error_deg:5.2f} deg (true pose given: "
            f"{1e3 * base.position_error_m:4.1f} mm {base.rotation_error_deg:4.2f} deg); "
            f"locate {rep.locate_ms[-1]:6.0f} ms, {rep.inliers} inliers {'ok' if good else 'MISS'}"
        )
    err = np.array(rows)
    print(
        f"  within 1 cm / 3 deg of the true object's grasp: {ok}/{args.trials}; median "
        f"{1e3 * np.median(err[:, 0]):.1f} mm {np.median(err[:, 1]):.2f} deg, worst "
        f"{1e3 * err[:, 0].max():.1f} mm {err[:, 1].max():.2f} deg"
    )


if __name__ == "__main__":
    main()
