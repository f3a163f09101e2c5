"""The voxel radiance field: device choice, the ray-box slab test, training on a box."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh
from mb_scene import SMALL
from scipy import ndimage

from sqgrasp.core.errors import InvalidInput
from sqgrasp.model_builder.build import decode_image, foreground_mask, visual_hull
from sqgrasp.model_builder.camera import camera_rays
from sqgrasp.model_builder.radiance_field import (
    FieldParams,
    Rays,
    ray_box,
    select_device,
    train_field,
)
from sqgrasp.model_builder.render import render


def test_auto_device_is_cuda_exactly_when_torch_sees_a_gpu() -> None:
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert select_device("auto").type == expected
    assert select_device(FieldParams().device).type == expected  # the default is auto
    assert select_device("cpu") == torch.device("cpu")


def test_unknown_or_absent_devices_are_refused() -> None:
    with pytest.raises(InvalidInput, match="device"):
        select_device("tpu0")
    with pytest.raises(InvalidInput, match="device"):
        select_device("mps")
    if not torch.cuda.is_available():
        with pytest.raises(InvalidInput, match="no CUDA GPU"):
            select_device("cuda")


def test_ray_box_entry_and_exit_distances() -> None:
    lower, upper = torch.tensor([-1.0, -1.0, -1.0]), torch.tensor([1.0, 1.0, 1.0])
    o = torch.tensor([[-3.0, 0.0, 0.0], [0.0, 0.0, 0.0], [-3.0, 5.0, 0.0]])
    d = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    near, far, hit = ray_box(o, d, lower, upper)
    assert hit.tolist() == [1.0, 1.0, 0.0]
    np.testing.assert_allclose(near[:2].numpy(), [2.0, 0.0])  # a ray from inside starts at 0
    np.testing.assert_allclose(far[:2].numpy(), [4.0, 1.0])


def test_trained_field_renders_the_depth_of_the_box(
    box_mesh: trimesh.Trimesh, box_views, box_poses
) -> None:
    ims, origins, dirs, masks = [], [], [], []
    for view, pose in zip(box_views, box_poses, strict=True):
        im = decode_image(view, SMALL)
        ims.append(im.reshape(-1, 3))
        masks.append(foreground_mask(im, 1.0))
        o, d = camera_rays(SMALL, pose)
        origins.append(o)
        dirs.append(d)
    lower, upper = np.full(3, -0.35), np.full(3, 0.35)
    hull = visual_hull(box_poses, masks, SMALL, lower, upper, 32)
    params = FieldParams(
        resolution=32, samples_per_ray=32, rays_per_batch=1024, iterations=80, device="cpu"
    )
    field, losses = train_field(
        np.concatenate(ims),
        np.concatenate(origins),
        np.concatenate(dirs),
        lower,
        upper,
        params,
        occupancy=hull,
    )
    assert len(losses) == 80
    assert np.mean(losses[-10:]) < 0.5 * np.mean(losses[:10])
    errors, misses, phantom = [], 0, 0
    for pose in box_poses[::3]:
        _, zdepth = render(box_mesh, SMALL, pose)
        o, d = camera_rays(SMALL, pose)
        est = field.render_depth(Rays.from_numpy(o, d), 96).numpy()
        true = zdepth.ravel() / (d @ pose[:3, 2])  # z-depth -> distance along the ray
        hit = zdepth.ravel() > 0
        both = hit & np.isfinite(est)
        errors.append(np.abs(est[both] - true[both]))
        misses += int((hit & ~np.isfinite(est)).sum())
        # Opacity outside the silhouette is allowed on its rim (a voxel is ~1.4 px here),
        # nowhere else.
        near = ndimage.binary_dilation(hit.reshape(zdepth.shape), iterations=2).ravel()
        phantom += int((~near & np.isfinite(est)).sum())
        n_hit = int(hit.sum())
        assert both.sum() >= 0.97 * n_hit
    err = np.concatenate(errors)
    # The box's faces come out within about a voxel (0.7 m / 31 = 2.3 cm): measured median
    # 1.1 cm, 90th percentile 2.7 cm.
    assert np.median(err) < 0.015
    assert np.quantile(err, 0.9) < 0.035
    assert phantom < 0.002 * len(err)


@pytest.mark.parametrize(
    "bad",
    [
        {"resolution": 4},
        {"iterations": 0},
        {"samples_per_ray": 1},
        {"rays_per_batch": 0},
        {"learning_rate": 0.0},
        {"background": 1.5},
    ],
)
def test_field_parameters_are_checked(bad: dict[str, float]) -> None:
    with pytest.raises(InvalidInput, match="field parameters"):
        FieldParams(**bad)  # type: ignore[arg-type]
