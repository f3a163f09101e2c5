"""Constants of the model-builder tests' synthetic scene (a module with a unique name:
``from conftest import ...`` would pick up whichever conftest was imported first)."""

from __future__ import annotations

from sqgrasp.model_builder.camera import Intrinsics

BOX_EXTENTS = (0.4, 0.3, 0.2)
# 96 x 72 px with a 70-degree horizontal field of view.
SMALL = Intrinsics(96, 72, 68.0, 68.0, 48.0, 36.0)
# Rings below and above: without low views the underside is never seen and stays solid.
ELEVATIONS = (-35.0, 5.0, 45.0)
