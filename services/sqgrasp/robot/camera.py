"""The hand camera on the robot side: frames, the ``Locate`` call's messages, and a simulated
camera that renders the object where the simulation (not the client) put it.

Spot's hand camera looks along the hand's +x; in OpenCV axes its image x is the hand's -y
and its image y the hand's -z (``HAND_FROM_CAMERA``). The simulated camera renders the
mesh with the procedural texture the service's rendered references use
(``perception.references.texture_cell``) but under another light, as a real scene differs
from the references; its depth is the renderer's z-depth, 0 where the object is not.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import NDArray
from PIL import Image

from superq.v1 import grasp_planner_pb2

from ..core.transforms import check_transform, invert_transform, rotation_angle
from ..model_builder.camera import SPOT_HAND_CAMERA, Intrinsics
from ..wire_pose import fill_pose, matrix_from_pose

FloatArray = NDArray[np.float64]

HAND_FROM_CAMERA = np.array(
    [[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)
LOCATE_TIMEOUT_S = 180.0
# The simulated scene's light (world frame): not the references' (model_builder.render).
_SUN = np.array([-0.5, 0.4, 0.77])
SCENE_LIGHT = {"direction": _SUN / np.linalg.norm(_SUN), "ambient": 0.25, "gain": 0.9}


@dataclass(frozen=True)
class CameraFrame:
    """One frame: rgb (h, w, 3) uint8, optional depth (h, w) [m], the camera and its pose."""

    rgb: NDArray[np.uint8]
    intrinsics: Intrinsics
    world_from_camera: FloatArray
    depth: FloatArray | None = None


@dataclass(frozen=True)
class Located:
    """The service's answer: world_from_object (4, 4), its confidence and the round trip."""

    world_from_object: FloatArray
    inliers: int
    matches: int
    reprojection_error_px: float
    depth_refined: bool
    depth_inlier_fraction: float
    server_seconds: float
    latency_s: float


def _png(array: NDArray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format="PNG")
    return buf.getvalue()


def locate_request(object_id: str, frame: CameraFrame) -> grasp_planner_pb2.LocateRequest:
    """The ``LocateRequest`` of a frame: PNG image, 16-bit millimetre depth PNG if any."""
    from ..perception.inputs import DEFAULT_DEPTH_SCALE, encode_depth_png

    k = frame.intrinsics
    req = grasp_planner_pb2.LocateRequest(object_id=object_id, image=_png(frame.rgb))
    req.intrinsics.width, req.intrinsics.height = k.width, k.height
    req.intrinsics.fx, req.intrinsics.fy, req.intrinsics.cx, req.intrinsics.cy = (
        k.fx,
        k.fy,
        k.cx,
        k.cy,
    )
    fill_pose(req.world_from_camera, frame.world_from_camera)
    if frame.depth is not None:
        req.depth = encode_depth_png(frame.depth, DEFAULT_DEPTH_SCALE)
        req.depth_scale = DEFAULT_DEPTH_SCALE
    return req


def located_from_response(resp: grasp_planner_pb2.LocateResponse, latency_s: float) -> Located:
    return Located(
        matrix_from_pose(resp.world_from_object, name="world_from_object"),
        int(resp.inliers),
        int(resp.matches),
        float(resp.reprojection_error_px),
        bool(resp.depth_refined),
        float(resp.depth_inlier_fraction),
        float(resp.seconds),
        latency_s,
    )


def pose_error(estimate: FloatArray, truth: FloatArray) -> tuple[float, float]:
    """(translation [m], rotation [deg]) between two (4, 4) poses."""
    return (
        float(np.linalg.norm(estimate[:3, 3] - truth[:3, 3])),
        float(np.degrees(rotation_angle(estimate[:3, :3].T @ truth[:3, :3]))),
    )


class SimulatedHandCamera:
    """Renders ``mesh`` at ``world_from_object`` (the simulation's truth) from the hand."""

    def __init__(
        self,
        mesh: trimesh.Trimesh,
        world_from_object: FloatArray,
        intrinsics: Intrinsics = SPOT_HAND_CAMERA,
        depth: bool = False,
    ) -> None:
        from ..perception.references import texture_cell

        self.mesh = mesh
        self.world_from_object = check_transform(world_from_object, name="world_from_object")
        self.intrinsics = intrinsics
        self.depth = depth
        self.cell = texture_cell(mesh)

    def capture(self, world_from_hand: FloatArray) -> CameraFrame:
        from ..model_builder.render import render

        world_from_camera = (
            check_transform(world_from_hand, name="world_from_hand") @ HAND_FROM_CAMERA
        )
        object_from_camera = invert_transform(self.world_from_object) @ world_from_camera
        light = self.world_from_object[:3, :3].T @ SCENE_LIGHT["direction"]  # object frame
        rgb, depth = render(
            self.mesh,
            self.intrinsics,
            object_from_camera,
            cell=self.cell,
            light=light,
            ambient=SCENE_LIGHT["ambient"],
            gain=SCENE_LIGHT["gain"],
        )
        return CameraFrame(rgb, self.intrinsics, world_from_camera, depth if self.depth else None)


# Where the hand looks from before a grasp: raised above the front of the body, the camera
# aimed at the ground ahead where the object is expected (not at the object itself: the
# client does not know where it is), 1.2-1.4 m from an object standing there.
LOOK_FROM_BODY_M = np.array([0.2, 0.0, 0.6])
LOOK_AT_BODY_M = np.array([1.05, 0.0, -0.27])


def look_hand_pose(world_from_body: FloatArray) -> FloatArray:
    """``world_from_hand`` (4, 4) of the look pose of a body at ``world_from_body``: hand +x
    toward the target, hand z as near to the world's up as that allows (an upright image)."""
    body = check_transform(world_from_body, name="world_from_body")
    eye = body[:3, :3] @ LOOK_FROM_BODY_M + body[:3, 3]
    target = body[:3, :3] @ LOOK_AT_BODY_M + body[:3, 3]
    x = (target - eye) / np.linalg.norm(target - eye)
    z = np.array([0.0, 0.0, 1.0]) - x[2] * x
    z /= np.linalg.norm(z)
    out = np.eye(4)
    out[:3, 0], out[:3, 1], out[:3, 2], out[:3, 3] = x, np.cross(z, x), z, eye
    return out
