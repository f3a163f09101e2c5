"""Shared synthetic scene for the model-builder tests: a 0.4 x 0.3 x 0.2 m box seen from
rings above and below it, at a small resolution so training takes seconds on 2 cores."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import torch
import trimesh
from mb_scene import BOX_EXTENTS, ELEVATIONS, SMALL

from sqgrasp.model_builder.build import ImageInput
from sqgrasp.model_builder.camera import orbit_poses
from sqgrasp.model_builder.synthetic import views


@pytest.fixture(scope="session")
def box_mesh() -> trimesh.Trimesh:
    return trimesh.creation.box(BOX_EXTENTS)


@pytest.fixture(scope="session")
def box_poses() -> list[np.ndarray]:
    return orbit_poses(15, 1.1, ELEVATIONS)


@pytest.fixture(scope="session")
def box_views(box_mesh: trimesh.Trimesh, box_poses: list[np.ndarray]) -> list[ImageInput]:
    return views(box_mesh, SMALL, box_poses)


@pytest.fixture(scope="module", autouse=True)
def _one_torch_thread() -> Iterator[None]:
    """One intra-op thread per test module (module scope, so it is in force before the
    module-scoped builds): results do not depend on it, and on a busy 2-core machine two
    OpenMP threads spin-wait for each other (a 1 MB fill then takes milliseconds)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
