"""Camera poses from images alone, with pycolmap (SIFT, exhaustive matching, incremental SfM).

COLMAP's reconstruction has an arbitrary frame and scale: the caller gives the metric scale
(``metres_per_unit``) from something it knows (a camera baseline, an object size).
"""

from __future__ import annotations

import logging
import tempfile
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from PIL import Image

from ..core.errors import FailedPrecondition, InvalidInput
from .camera import Intrinsics

log = logging.getLogger(__name__)


def estimate_poses(images: list[NDArray[np.uint8]], intr: Intrinsics, seed: int = 0,
                   ) -> tuple[list[NDArray[np.float64] | None], NDArray[np.float64]]:
    """world_from_camera (4, 4) per image (None where not registered), and sparse points (m, 3).

    Raises FailedPrecondition when fewer than 3 images register (too little texture or overlap).
    """
    import pycolmap  # heavy import, only when poses must be estimated

    if len(images) < 3:
        raise InvalidInput(f"pose estimation needs at least 3 images, got {len(images)}")
    pycolmap.set_random_seed(seed)
    with tempfile.TemporaryDirectory(prefix="sqgrasp-sfm-") as tmp:
        root = Path(tmp)
        img_dir = root / "images"
        img_dir.mkdir()
        names = []
        for i, im in enumerate(images):
            name = f"{i:04d}.png"
            Image.fromarray(im).save(img_dir / name)
            names.append(name)
        db = root / "database.db"
        reader = pycolmap.ImageReaderOptions()
        reader.camera_model = "PINHOLE"
        reader.camera_params = f"{intr.fx},{intr.fy},{intr.cx},{intr.cy}"
        extraction = pycolmap.FeatureExtractionOptions()
        extraction.use_gpu = False
        extraction.num_threads = 2
        pycolmap.extract_features(db, img_dir, camera_mode=pycolmap.CameraMode.SINGLE,
                                  reader_options=reader, extraction_options=extraction,
                                  device=pycolmap.Device.cpu)
        pycolmap.match_exhaustive(db, device=pycolmap.Device.cpu)
        opts = pycolmap.IncrementalPipelineOptions()
        opts.random_seed = seed
        opts.num_threads = 2
        opts.ba_refine_focal_length = False
        opts.ba_refine_principal_point = False
        opts.ba_refine_extra_params = False
        out = root / "sparse"
        out.mkdir()
        maps = pycolmap.incremental_mapping(db, img_dir, out, options=opts)
        if not maps:
            raise FailedPrecondition("pose estimation failed: no images could be registered "
                                     "(too little texture or overlap between views)")
        rec = max(maps.values(), key=lambda r: r.num_reg_images())
        poses: list[NDArray[np.float64] | None] = [None] * len(images)
        for image in rec.images.values():
            if not image.has_pose:
                continue
            cam_from_world = image.cam_from_world()
            m = np.eye(4)
            m[:3, :4] = cam_from_world.inverse().matrix()
            poses[names.index(image.name)] = m
        n_reg = sum(p is not None for p in poses)
        if n_reg < 3:
            raise FailedPrecondition(f"pose estimation registered only {n_reg} of {len(images)} images")
        points = np.array([p.xyz for p in rec.points3D.values()], dtype=np.float64).reshape(-1, 3)
        log.info("pycolmap registered %d/%d images, %d points", n_reg, len(images), len(points))
        return poses, points
