"""Model building for the engine: requests checked, images stored, the build job run, a
built model's views read back.

The Engine owns one :class:`ModelBuilding` and delegates ``build_model``, ``model_views`` and
the ``build_model`` job to it. The builder itself (images -> mesh in metres) is
:func:`radiance_field_builder` unless a test injects a cheaper one; it and the image decoder
are imported on first use, as torch takes seconds to load.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import time
from collections.abc import Callable
from dataclasses import asdict, replace
from typing import Any

import numpy as np

from ..core.errors import FailedPrecondition, InvalidInput, NotFound
from ..core.transforms import check_pose
from ..jobs.base import JobQueue
from ..jobs.records import JobRecord, Progress, scaled_progress
from ..records import BuildOptions, ImageInput, MeshRecord, ModelViews
from ..store import codecs, keys
from ..store.base import ArtifactRef, ArtifactStore, cached, provenance

log = logging.getLogger(__name__)

IMAGES_VERSION = "1"
# 2: the build's camera poses are kept (ModelBuilding.model_views); 3: the field trains
# 900 steps of 1024 rays (was 300 of 2048), a different mesh from the same request; 4: views
# of a textured scene without masks are isolated by the region the cameras look at (they
# were trained whole), and the artifact says how the object was isolated; 5: with those
# masks a point is freed only by the silhouettes of two views, not one (a different mesh);
# 6: pycolmap's poses are repeatable (other poses than 5's) and the isolation's region
# reaches the top of the sphere every view sees (a chair's back is no longer cut off).
MODEL_VERSION = "6"

MIN_IMAGES = 3
MAX_IMAGES = 400
MIN_FIELD_RESOLUTION, MAX_FIELD_RESOLUTION = 8, 256
# Training steps a request may ask for (0: the default); FieldParams' own bound, checked here
# so that a request beyond it is refused before anything is stored, not failed in the job.
MAX_BUILD_ITERATIONS = 100_000
_IMAGE_FORMATS = frozenset({"PNG", "JPEG"})

#: builder(images, options, progress) -> (mesh in metres, info dict); the default trains a
#: radiance field (sqgrasp.model_builder), tests inject a cheaper one.
ModelBuilderFn = Callable[
    [list[ImageInput], BuildOptions, Progress | None], tuple[Any, dict[str, Any]]
]


def check_build_request(images: list[ImageInput], options: BuildOptions) -> None:
    """InvalidInput naming the first thing wrong with a model-building request."""
    from PIL import Image, UnidentifiedImageError

    from .camera import Intrinsics

    if not MIN_IMAGES <= len(images) <= MAX_IMAGES:
        raise InvalidInput(
            f"build_model needs {MIN_IMAGES}..{MAX_IMAGES} images, got {len(images)}"
        )
    if not (np.isfinite(options.metres_per_unit) and options.metres_per_unit > 0):
        raise InvalidInput(f"metres_per_unit must be > 0, got {options.metres_per_unit!r}")
    if (
        options.field_resolution
        and not MIN_FIELD_RESOLUTION <= options.field_resolution <= MAX_FIELD_RESOLUTION
    ):
        raise InvalidInput(
            f"field_resolution must be 0 (default) or {MIN_FIELD_RESOLUTION}..{MAX_FIELD_RESOLUTION}, "
            f"got {options.field_resolution}"
        )
    if not 0 <= options.iterations <= MAX_BUILD_ITERATIONS:
        raise InvalidInput(
            f"iterations must be 0 (default) or 1..{MAX_BUILD_ITERATIONS}, got {options.iterations}"
        )
    if not options.intrinsics:
        raise InvalidInput(
            "options.intrinsics: required (width, height, fx, fy, cx, cy of the camera)"
        )
    intr = Intrinsics(**options.intrinsics)  # raises InvalidInput on a bad size or focal length
    seen: set[str] = set()
    for i, im in enumerate(images):
        if im.name in seen:
            raise InvalidInput(f"image {i}: duplicate name {im.name!r}")
        seen.add(im.name)
    for i, im in enumerate(images):
        if not im.data:
            raise InvalidInput(f"image {i} ({im.name!r}) is empty")
        try:
            with Image.open(io.BytesIO(im.data)) as decoded:  # reads the header only
                fmt, size = decoded.format, decoded.size
        except (UnidentifiedImageError, OSError):
            raise InvalidInput(f"image {i} ({im.name!r}) is not a PNG or JPEG") from None
        if fmt not in _IMAGE_FORMATS:
            raise InvalidInput(f"image {i} ({im.name!r}) is {fmt}; send PNG or JPEG")
        if size != (intr.width, intr.height):
            raise InvalidInput(
                f"image {i} ({im.name!r}) is {size[0]}x{size[1]} px, the intrinsics say "
                f"{intr.width}x{intr.height}"
            )
        if im.world_from_camera is not None:
            check_pose(im.world_from_camera, name=f"image {i} world_from_camera")


def radiance_field_builder(
    images: list[ImageInput], options: BuildOptions, progress: Progress | None
) -> tuple[Any, dict[str, Any]]:
    """The real builder: poses (given or pycolmap) -> voxel radiance field -> metric mesh."""
    from . import build
    from .camera import Intrinsics
    from .radiance_field import FieldParams

    if not options.intrinsics:
        raise InvalidInput("options.intrinsics: required")
    field_params = FieldParams(seed=int(options.seed))
    if options.iterations:
        field_params = replace(field_params, iterations=int(options.iterations))
    if options.field_resolution:
        field_params = replace(field_params, resolution=int(options.field_resolution))
    opts = build.BuildOptions(
        name=options.name or "model",
        metres_per_unit=float(options.metres_per_unit),
        field=field_params,
    )
    result = build.build_model(
        [build.ImageInput(im.name, im.data, im.world_from_camera) for im in images],
        Intrinsics(**options.intrinsics),
        opts,
        progress,
    )
    info = dict(result.info)
    # The poses in the mesh's frame (metres): the model's views double as the references of
    # object pose estimation (Engine.model_views).
    info["world_from_camera"] = [
        None if p is None else np.asarray(p).tolist() for p in result.world_from_camera
    ]
    return result.mesh, info


#: store_mesh(mesh in metres, params) -> the stored mesh's record (the Engine's).
StoreMeshFn = Callable[[Any, dict[str, Any]], MeshRecord]


class ModelBuilding:
    """Model building over the Engine's store and job queue.

    Parameters
    ----------
    store, jobs : the Engine's
    store_mesh : how a built mesh is stored (the Engine's, as for an uploaded mesh)
    builder : images -> mesh; default :func:`radiance_field_builder`
    """

    def __init__(
        self,
        store: ArtifactStore,
        jobs: JobQueue,
        store_mesh: StoreMeshFn,
        builder: ModelBuilderFn | None = None,
    ) -> None:
        self.store = store
        self.jobs = jobs
        self._store_mesh = store_mesh
        self._builder = builder or radiance_field_builder

    def build_model(
        self, images: list[ImageInput], options: BuildOptions | None = None
    ) -> JobRecord:
        """Check the images, store them as an artifact and submit the model-building job.

        Everything a client can get wrong (count, empty or undecodable images, sizes that
        disagree with the intrinsics, bad poses, scale) raises InvalidInput here, before
        anything is stored; the job itself only trains and meshes.
        """
        options = options or BuildOptions()
        check_build_request(images, options)
        names = [im.name for im in images]
        poses = [
            None
            if im.world_from_camera is None
            else np.asarray(im.world_from_camera, dtype=np.float64)
            for im in images
        ]
        digests = [f"blob:sha256:{hashlib.sha256(im.data).hexdigest()}" for im in images]
        images_id = keys.artifact_id(
            "images", digests, {"names": names, "poses": poses}, IMAGES_VERSION
        )
        if not self.store.exists(images_id):
            self.store.put_if_absent(
                images_id,
                codecs.encode_images(names, [im.data for im in images], poses),
                provenance(
                    digests, {"names": names}, {"images": IMAGES_VERSION}, count=len(images)
                ),
            )
        opts = asdict(options)
        model_id = keys.artifact_id("model", [images_id], opts, MODEL_VERSION)
        return self.jobs.submit(
            "build_model", model_id, {"images_id": images_id, "options": opts, "model_id": model_id}
        )

    def model_views(self, mesh_id: str) -> ModelViews:
        """The images a built model's mesh was made from, with their poses in the mesh's frame:
        the references of object pose estimation (``perception.object_pose``).

        FailedPrecondition for a mesh that was uploaded rather than built from images, or
        built before the views were kept (the Engine has checked that the mesh exists).
        """
        model_id = self.store.metadata(mesh_id).get("params", {}).get("model_id")
        if not model_id:
            raise FailedPrecondition(
                f"mesh {mesh_id} was uploaded, not built from images: it has no views"
            )
        try:
            meta = self.store.metadata(model_id)
        except NotFound:
            raise FailedPrecondition(
                f"the model record of mesh {mesh_id} is gone; build it again"
            ) from None
        poses = meta.get("build", {}).get("world_from_camera")
        intrinsics = meta.get("params", {}).get("intrinsics")
        if poses is None or not intrinsics:
            raise FailedPrecondition(
                f"mesh {mesh_id} was built before its views were kept; build it again"
            )
        names, blobs, _ = codecs.decode_images(self.store.get(meta["inputs"][0]))
        return ModelViews(
            names,
            blobs,
            [None if p is None else np.asarray(p, dtype=np.float64) for p in poses],
            dict(intrinsics),
        )

    def run(
        self, images_id: str, options: dict[str, Any], model_id: str, progress: Progress | None
    ) -> ArtifactRef:
        """The ``build_model`` job: train and mesh, store the mesh and the model record; the
        stored mesh's ref (at once when an earlier run built it)."""
        found = cached(self.store, model_id, lambda b: json.loads(b.decode()))
        if found is not None and self.store.exists(found[0]["mesh_id"]):
            return self.store.ref(found[0]["mesh_id"])
        names, blobs, poses = codecs.decode_images(self.store.get(images_id))
        t0 = time.perf_counter()
        mesh, info = self._builder(
            [ImageInput(n, b, p) for n, b, p in zip(names, blobs, poses, strict=True)],
            BuildOptions(**options),
            scaled_progress(progress, 0.0, 0.95),
        )
        mesh_rec = self._store_mesh(mesh, {"file_type": "model", "model_id": model_id})
        seconds = time.perf_counter() - t0
        self.store.put_if_absent(
            model_id,
            json.dumps({"mesh_id": mesh_rec.mesh_id}).encode(),
            provenance(
                [images_id],
                options,
                {"model": MODEL_VERSION},
                seconds,
                mesh_id=mesh_rec.mesh_id,
                build=info,
            ),
        )
        log.info(
            "built model %s -> mesh %s (%d faces) in %.1f s",
            model_id,
            mesh_rec.mesh_id,
            mesh_rec.stats.get("faces", 0),
            seconds,
        )
        return mesh_rec.artifact
