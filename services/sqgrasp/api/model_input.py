"""Model-building requests on the wire -> the model builder's inputs.

gRPC clients stream ``BuildModelChunk`` messages (the options first, then image chunks,
chunks of one image name concatenated); REST clients post one ``BuildModelRequest``.
Both end up here.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import TYPE_CHECKING

from superq.v1 import model_builder_pb2

from ..core.errors import InvalidInput
from ..wire_pose import matrix_from_pose

if TYPE_CHECKING:
    from ..records import BuildOptions, ImageInput
    from ..wire_pose import FloatArray

MAX_IMAGES = 400


def images_from_chunks(chunks: Iterable[model_builder_pb2.ImageChunk]) -> list[ImageInput]:
    """Concatenate chunks by image name (first-seen order) into the builder's ImageInputs.

    A pose may ride on any chunk of its image (usually the first); two different poses for
    one image are an error.
    """
    from ..records import ImageInput

    data: dict[str, bytearray] = {}
    poses: dict[str, FloatArray] = {}
    for i, c in enumerate(chunks):
        if not c.image_name:
            raise InvalidInput(f"images[{i}].image_name: required")
        data.setdefault(c.image_name, bytearray()).extend(c.data)
        if c.has_pose or c.HasField("world_from_camera"):
            pose = matrix_from_pose(c.world_from_camera, name=f"images[{i}].world_from_camera")
            prev = poses.get(c.image_name)
            if prev is not None and not (abs(prev - pose) < 1e-9).all():
                raise InvalidInput(f"images[{i}]: two different poses for image {c.image_name!r}")
            poses[c.image_name] = pose
        if len(data) > MAX_IMAGES:
            raise InvalidInput(f"too many images: more than {MAX_IMAGES}")
    for name, blob in data.items():
        if not blob:
            raise InvalidInput(f"image {name!r}: no data")
    return [
        ImageInput(name=n, data=bytes(b), world_from_camera=poses.get(n)) for n, b in data.items()
    ]


def images_from_request(req: model_builder_pb2.BuildModelRequest) -> list[ImageInput]:
    """A REST request's images: each entry is one whole image (no chunks to join, so a name
    given twice is refused rather than joined into one file)."""
    seen: set[str] = set()
    for i, c in enumerate(req.images):
        if c.image_name in seen:
            raise InvalidInput(f"images[{i}].image_name: {c.image_name!r} given twice")
        seen.add(c.image_name)
    return images_from_chunks(req.images)


def options_from_proto(opts: model_builder_pb2.BuildOptions) -> BuildOptions:
    """Wire BuildOptions -> the Engine's BuildOptions (0 values mean the defaults)."""
    from ..records import BuildOptions

    if not math.isfinite(opts.metres_per_unit) or opts.metres_per_unit < 0:
        raise InvalidInput(
            f"options.metres_per_unit must be > 0 (0 means 1), got {opts.metres_per_unit}"
        )
    intrinsics = None
    if opts.HasField("intrinsics"):
        i = opts.intrinsics
        intrinsics = {
            "width": i.width,
            "height": i.height,
            "fx": i.fx,
            "fy": i.fy,
            "cx": i.cx,
            "cy": i.cy,
        }
    return BuildOptions(
        name=opts.name,
        intrinsics=intrinsics,
        metres_per_unit=opts.metres_per_unit or 1.0,
        iterations=int(opts.iterations),
        seed=int(opts.seed),
        field_resolution=int(opts.field_resolution),
    )
