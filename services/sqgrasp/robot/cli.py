"""``sqgrasp robot``: the robot side of the loop against a running grasp service.

Three ways to run it:

``--sim``
    A simulated Spot arm (``sim.SimulatedArm``) publishes its hand pose into the stream at
    ``--rate`` Hz and executes the chosen grasp's ``RobotCommand`` protos: stream, pick (the
    first of the ``--k`` nearest that passes the safety checks), pre-grasp, grasp, close. It
    prints the per-answer latency (p50/p99) and the hand's final pose error against the grasp;
    ``--json`` prints one object instead.
``--dry-run``
    The same up to the pick, then the commands are printed as protobuf text and nothing moves
    (poses from the simulated robot, or from a real one with ``--robot``).
``--robot HOST[:PORT]``
    A real Spot. Credentials come from ``BOSDYN_CLIENT_USERNAME`` / ``BOSDYN_CLIENT_PASSWORD``
    (the environment only, never a file); the object pose must be given (from pose estimation).

The service address is ``--address`` (default ``$SQ_ROBOT_ADDRESS`` or the local service,
127.0.0.1:50051); TLS and a token come from the ``SQ_ROBOT_*`` environment (``connection.py``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

from ..cli_args import pose_arg, pose_text
from ..core.constants import UP_AXES
from ..core.errors import InvalidInput

# numpy and bosdyn (robot.frames) load in the commands, not for ``sqgrasp --help``.
if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from .client import GraspPlannerClient
    from .sim import SimulatedArm

    FloatArray = NDArray[np.float64]

T = TypeVar("T")


def _limits_arg(text: str) -> Any:
    """argparse type: a JSON object of ``ReachabilityLimits`` fields."""
    from .safety import ReachabilityLimits

    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise argparse.ArgumentTypeError(f"--limits wants a JSON object: {err}") from None
    if not isinstance(data, dict):
        raise argparse.ArgumentTypeError("--limits wants a JSON object")
    try:
        return ReachabilityLimits.from_dict(data)
    except (InvalidInput, TypeError, ValueError) as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def object_on_the_ground(
    bounds_min: FloatArray,
    bounds_max: FloatArray,
    world_from_body: FloatArray,
    ground_z: float,
    distance_m: float,
) -> FloatArray:
    """``world_from_object`` that stands the mesh on the ground ``distance_m`` ahead of the body.

    Parameters
    ----------
    bounds_min, bounds_max : (3,) float
        The mesh's axis-aligned bounds in its own frame [m] (z up).
    world_from_body : (4, 4) float
    ground_z : float
        Ground height in the world [m].

    The object keeps the body's heading (a yaw only); its footprint centre lands on the body's
    x axis, its lowest point on the ground.
    """
    heading = world_from_body[:3, 0].copy()
    heading[2] = 0.0
    import numpy as np

    norm = float(np.linalg.norm(heading))
    if norm < 1e-9:
        raise InvalidInput("the body's x axis is vertical: give --world-from-object")
    heading /= norm
    out = np.eye(4)
    out[:3, :3] = np.array([heading, [-heading[1], heading[0], 0.0], [0.0, 0.0, 1.0]]).T
    centre = 0.5 * (np.asarray(bounds_min) + np.asarray(bounds_max))
    target = world_from_body[:3, 3] + distance_m * heading
    out[:2, 3] = target[:2] - (out[:3, :3] @ centre)[:2]
    out[2, 3] = ground_z - bounds_min[2]
    return out


def _world_frame(text: str) -> str:
    """argparse type: one of robot.frames.WORLD_FRAMES (bosdyn loads on use, not for --help)."""
    from .frames import WORLD_FRAMES

    if text not in WORLD_FRAMES:
        raise argparse.ArgumentTypeError(f"choose from {', '.join(WORLD_FRAMES)}, got {text!r}")
    return text


def random_object_pose(
    bounds_min: FloatArray,
    bounds_max: FloatArray,
    world_from_body: FloatArray,
    ground_z: float,
    seed: int,
) -> FloatArray:
    """A seeded ``world_from_object`` on the ground ahead of the body (0.95-1.15 m ahead,
    up to 0.1 m aside, any heading): where ``--camera`` hides the object from the client."""
    import numpy as np

    rng = np.random.default_rng(seed)
    base = object_on_the_ground(
        bounds_min, bounds_max, world_from_body, ground_z, float(rng.uniform(0.95, 1.15))
    )
    centre = base[:3, :3] @ (0.5 * (np.asarray(bounds_min) + np.asarray(bounds_max))) + base[:3, 3]
    yaw = float(rng.uniform(0.0, 2.0 * np.pi))
    turn = np.eye(4)
    turn[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    turn[:2, 3] = centre[:2] - turn[:2, :2] @ centre[:2]
    turn[:3, 3] += float(rng.uniform(-0.1, 0.1)) * world_from_body[:3, 1]
    return turn @ base


def _sim_mesh(args: argparse.Namespace, object_id: str) -> Any:
    """The mesh the simulated camera renders: ``--mesh``, or the object's from ``--store``
    (the simulation's world, read where the service keeps it; the client never sees it)."""
    from ..core.mesh_io import load_mesh

    if args.mesh is not None:
        return load_mesh(args.mesh, scale=args.scale)
    from ..cli_args import engine_from_args

    engine = engine_from_args(args)
    try:
        return engine.load_mesh(object_id)
    finally:
        engine.close()


def _vec(v: Any) -> FloatArray:
    import numpy as np

    return np.array([v.x, v.y, v.z], dtype=np.float64)


def _placed(
    client: GraspPlannerClient,
    object_id: str,
    sim: SimulatedArm,
    place: Callable[[FloatArray, FloatArray, FloatArray, float, T], FloatArray],
    arg: T,
) -> FloatArray:
    """``place(bounds_min, bounds_max, world_from_body, ground_z, arg)`` for the object's mesh
    (its bounds as the service reports them) beside the simulated robot ``sim``:
    :func:`object_on_the_ground` or :func:`random_object_pose`."""
    stats = client.get_mesh(object_id).stats
    lo, hi = _vec(stats.bounds_min), _vec(stats.bounds_max)
    return place(lo, hi, sim.world_from_body, sim.ground_z, arg)


def _print_text(report: Any, object_id: str, world_from_object: FloatArray, mode: str) -> None:
    """The human summary; every line starts with '#' so dry-run output parses as protobuf text."""
    import numpy as np

    chosen = report.verdicts[-1].reason if report.verdicts else "-"
    lines = [
        f"# object {object_id} at world_from_object {pose_text(world_from_object)}",
        f"# {mode}: chose grasp #{report.chosen_index} of the nearest ({chosen}); "
        f"refused before it: {[v.reason for v in report.verdicts if not v.ok]}",
        f"# answers {report.answers}, latency per answer p50 {report.latency_ms(50):.2f} ms, "
        f"p99 {report.latency_ms(99):.2f} ms",
    ]
    if np.isfinite(report.position_error_m):
        lines.append(
            f"# hand pose error at close: {report.position_error_m * 1e3:.2f} mm, "
            f"{report.rotation_error_deg:.3f} deg (sim {report.sim_seconds:.2f} s, "
            f"wall {report.wall_seconds:.2f} s)"
        )
    if report.locate_ms:
        lines.append(
            f"# located from the hand camera: {report.locate_ms[0]:.0f} ms, {report.inliers} "
            f"inliers; pose error {report.pose_error_m * 1e3:.1f} mm, "
            f"{report.pose_error_deg:.2f} deg; hand at close against the true object's grasp: "
            f"{report.true_grasp_error_m * 1e3:.1f} mm, {report.true_grasp_error_deg:.2f} deg"
        )
    lines.append(f"# commands: {', '.join(c.name for c in report.commands)}")
    sys.stdout.write("\n".join(lines) + "\n")


def print_commands_text(commands: list[Any]) -> None:
    """Each command as protobuf text after a '# step i/n: name' line."""
    for i, step in enumerate(commands, 1):
        sys.stdout.write(f"# step {i}/{len(commands)}: {step.name}\n{step.to_text()}")


def cmd_robot(args: argparse.Namespace) -> int:
    from .camera import SimulatedHandCamera, look_hand_pose
    from .client import GraspPlannerClient
    from .loop import LoopConfig, plan_dry_run, run_camera_sim_loop, run_robot_loop, run_sim_loop
    from .safety import SPOT_LIMITS
    from .sim import SimulatedArm, spot_ready_pose, spot_standing_body
    from .spot import GraspMotion, SpotRobot

    if not (args.sim or args.robot or args.dry_run):
        raise InvalidInput("choose --sim, --dry-run or --robot HOST[:PORT]")
    if args.object is None and args.mesh is None:
        raise InvalidInput("name the object: --object ID (already on the service) or --mesh PATH")
    if args.robot and args.world_from_object is None:
        raise InvalidInput(
            "--robot needs --world-from-object (the object's pose in the "
            f"{args.frame} frame, from pose estimation)"
        )
    if args.camera and not args.sim:
        raise InvalidInput("--camera runs on the simulated arm: add --sim")
    if args.camera and args.world_from_object is not None:
        raise InvalidInput("--camera locates the object from images: drop --world-from-object")
    if not args.rate > 0:
        raise InvalidInput(f"--rate must be > 0 Hz, got {args.rate}")
    motion = GraspMotion(
        pregrasp_m=args.pregrasp,
        frame_name=args.frame,
        follow_arm=not args.no_follow_arm,
        after=args.after,
    )
    config = LoopConfig(
        settle_ticks=args.settle,
        motion=motion,
        limits=args.limits or SPOT_LIMITS,
        realtime=not args.fast,
    )

    # The robot first: a missing credential or a robot that does not answer fails before
    # anything is uploaded or planned.
    robot = (
        SpotRobot(args.robot, frame_name=args.frame, take_control=not args.dry_run)
        if args.robot
        else None
    )
    try:
        with GraspPlannerClient(args.address) as client:
            object_id = client.ensure_object(
                args.object,
                mesh_path=args.mesh,
                scale=args.scale,
                gripper=args.gripper,
                up_axis=args.up_axis or "",
            )
            sim = None
            if robot is None:
                body = spot_standing_body()
                sim = SimulatedArm(
                    look_hand_pose(body) if args.camera else spot_ready_pose(body),
                    world_from_body=body,
                    frame_name=args.frame,
                    rate_hz=args.rate,
                )
            if args.camera:
                assert sim is not None
                truth = _placed(client, object_id, sim, random_object_pose, args.seed)
                camera = SimulatedHandCamera(_sim_mesh(args, object_id), truth, depth=args.depth)
                with client.stream(object_id, k=args.k, gripper=args.gripper) as stream:
                    report = run_camera_sim_loop(client, object_id, stream, sim, camera, config)
                return _print_report(args, report, object_id, truth, "sim, camera")
            world_from_object = args.world_from_object
            if world_from_object is None:
                assert sim is not None
                world_from_object = _placed(
                    client, object_id, sim, object_on_the_ground, args.object_distance
                )
            with client.stream(object_id, k=args.k, gripper=args.gripper) as stream:
                if robot is not None:
                    report = run_robot_loop(
                        stream,
                        robot,
                        world_from_object,
                        config,
                        rate_hz=args.rate,
                        execute=not args.dry_run,
                    )
                elif args.dry_run:
                    report = plan_dry_run(stream, sim, world_from_object, config)
                else:
                    report = run_sim_loop(stream, sim, world_from_object, config)
    finally:
        if robot is not None:
            robot.close()

    mode = "dry run" if args.dry_run else ("robot" if robot is not None else "sim")
    return _print_report(args, report, object_id, world_from_object, mode)


def _print_report(
    args: argparse.Namespace, report: Any, object_id: str, world_from_object: FloatArray, mode: str
) -> int:
    if args.json:
        json.dump(report.to_json(), sys.stdout)
        sys.stdout.write("\n")
        return 0
    _print_text(report, object_id, world_from_object, mode)
    if args.dry_run:
        print_commands_text(report.commands)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``robot`` sub-command."""
    p = subparsers.add_parser(
        "robot",
        help="robot-side loop: stream hand poses, pick a grasp, run it (sim or Spot)",
        description=__doc__.split("\n\n", 1)[1].split("\n\nThe service", 1)[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument("--sim", action="store_true", help="run on the simulated arm")
    where.add_argument(
        "--robot",
        metavar="HOST[:PORT]",
        default=None,
        help="a real Spot (credentials: BOSDYN_CLIENT_USERNAME/PASSWORD)",
    )
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="pick a grasp and print its commands as protobuf text; move nothing",
    )
    what = p.add_mutually_exclusive_group()
    what.add_argument(
        "--object", metavar="ID", default=None, help="an object (mesh) id on the service"
    )
    what.add_argument("--mesh", metavar="PATH", default=None, help="upload this mesh first")
    p.add_argument("--scale", type=float, default=1.0, help="with --mesh: metres per mesh unit")
    p.add_argument(
        "--up-axis",
        choices=UP_AXES,
        default=None,
        help="with --mesh: the file's up axis, turned to the object's +z (the shared chairs: y)",
    )
    p.add_argument(
        "--address",
        metavar="HOST:PORT",
        default=None,
        help="grasp service (default $SQ_ROBOT_ADDRESS or the local 127.0.0.1:50051)",
    )
    p.add_argument(
        "--camera",
        action="store_true",
        help="sim: place the object at a random --seed pose the client does not know and "
        "locate it from rendered hand-camera images (the service's Locate)",
    )
    p.add_argument("--depth", action="store_true", help="--camera: send the hand's depth image too")
    p.add_argument(
        "--seed", type=int, default=0, help="--camera: seed of the object's pose (default 0)"
    )
    p.add_argument(
        "--store",
        default=None,
        help="--camera with --object: the store the simulated world reads the mesh from "
        "(default $SQ_STORE or .sqgrasp/store, as sqgrasp serve)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--k", type=int, default=5, help="nearest grasps asked per pose (default 5)")
    p.add_argument(
        "--rate", type=float, default=50.0, help="hand pose stream rate [Hz] (default 50)"
    )
    p.add_argument(
        "--fast",
        action="store_true",
        help="sim: do not sleep to keep --rate (sim time still steps 1/rate per tick)",
    )
    p.add_argument(
        "--pregrasp",
        type=float,
        default=0.15,
        metavar="M",
        help="pre-grasp back-off along the approach axis [m] (default 0.15)",
    )
    p.add_argument(
        "--settle", type=int, default=10, help="answers streamed before the pick (default 10)"
    )
    p.add_argument(
        "--frame",
        type=_world_frame,
        default="odom",
        metavar="{odom,vision}",
        help="world frame of the arm commands (default odom)",
    )
    p.add_argument(
        "--after",
        choices=("hold", "back_off"),
        default="hold",
        help="after closing: hold, or back off to the pre-grasp pose",
    )
    p.add_argument(
        "--no-follow-arm",
        action="store_true",
        help="do not let the body follow the arm (follow_arm_command)",
    )
    p.add_argument(
        "--gripper", default="spot", help="gripper preset of the grasp set (default spot)"
    )
    p.add_argument(
        "--world-from-object",
        type=pose_arg,
        default=None,
        metavar="'x y z qw qx qy qz'",
        help="object pose in the world frame (default sim: on the ground ahead)",
    )
    p.add_argument(
        "--object-distance",
        type=float,
        default=1.0,
        metavar="M",
        help="sim: object centre distance ahead of the body [m] (default 1.0)",
    )
    p.add_argument(
        "--limits",
        type=_limits_arg,
        default=None,
        metavar="JSON",
        help="reachability limits, e.g. '{\"max_distance_from_body_m\": 1.1}'",
    )
    p.set_defaults(func=cmd_robot)
