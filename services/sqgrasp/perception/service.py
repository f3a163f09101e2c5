"""Locate for the engine: an object's stored references, made once, and a frame located.

The Engine owns one :class:`Locating` and delegates ``references`` and ``locate`` to it.
The references of a mesh (``perception.references``) are an artifact keyed by the mesh id,
the reference parameters and ``REFERENCES_VERSION``: a built model's own views when the
mesh was built from images, else ``Settings.reference_views`` views rendered from the
mesh (and half as many near ones). They are made on the object's first Locate (16-55 s
on the shared 2 cores at load 6-8 for 80 + 40 views) under
a per-id lock, and the decoded sets of the last few objects are kept in memory.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

from ..concurrency import LRU, KeyLocks
from ..core.errors import FailedPrecondition, InvalidInput
from ..core.mesh_io import own_colours
from ..core.transforms import check_pose
from ..records import LocateInput, LocateRecord
from ..settings import Settings
from ..store import codecs, keys
from ..store.base import ArtifactRef, ArtifactStore, cached, provenance
from . import references as refs

log = logging.getLogger(__name__)

REFERENCE_SETS_IN_MEMORY = 8  # decoded sets kept (a few MB each)


class Locating:
    """See the module docstring. ``load_mesh(id)`` and ``model_views(id)`` are the
    Engine's (NotFound for an unknown mesh; FailedPrecondition: not built from images)."""

    def __init__(
        self,
        store: ArtifactStore,
        settings: Settings,
        load_mesh: Callable[[str], Any],
        model_views: Callable[[str], Any],
    ) -> None:
        self.store = store
        self.settings = settings
        self._load_mesh = load_mesh
        self._model_views = model_views
        self._locks = KeyLocks()
        self._sets = LRU(REFERENCE_SETS_IN_MEMORY)

    def references_id(self, mesh_id: str) -> str:
        params = {
            "views": self.settings.reference_views,
            "texture_cells": refs.TEXTURE_CELLS,
            "fill": refs.REFERENCE_FILL,
            "surface_samples": refs.SURFACE_SAMPLES,
        }
        return keys.artifact_id("references", [mesh_id], params, refs.REFERENCES_VERSION)

    def references(self, mesh_id: str) -> tuple[refs.ReferenceSet, ArtifactRef]:
        """The references of ``mesh_id`` and their artifact: in memory, stored, or made now."""
        ref_id = self.references_id(mesh_id)
        found = self._sets.get(ref_id)
        if found is not None:
            return found
        with self._locks.hold(ref_id):
            found = self._sets.get(ref_id)
            if found is None:
                stored = cached(self.store, ref_id, codecs.decode_references)
                if stored is None:
                    stored = self._make(mesh_id, ref_id)
                found = (stored[0], ArtifactRef(ref_id, "references", int(stored[1]["size"])))
                self._sets.put(ref_id, found)
        return found

    def _make(self, mesh_id: str, ref_id: str) -> tuple[refs.ReferenceSet, dict[str, Any]]:
        mesh = self._load_mesh(mesh_id)
        t0 = time.perf_counter()
        try:
            made = refs.model_view_references(mesh, self._model_views(mesh_id))
        except FailedPrecondition:  # uploaded, not built from images: render its views
            made = refs.rendered_references(mesh, n_views=self.settings.reference_views)
        payload = codecs.encode_references(made)
        seconds = time.perf_counter() - t0
        self.store.put_if_absent(
            ref_id,
            payload,
            provenance(
                [mesh_id],
                {
                    "source": made.source,
                    "views": len(made.views),
                    "appearance": "procedural texture"
                    if own_colours(mesh) is None
                    else "mesh colours",
                },
                {"references": refs.REFERENCES_VERSION},
                seconds,
                keypoints=made.keypoints,
                mesh_id=mesh_id,
            ),
        )
        log.info(
            "made %d %s references of %s (%d keypoints) in %.1f s",
            len(made.views),
            made.source,
            mesh_id,
            made.keypoints,
            seconds,
        )
        # The decoded payload is the set used, fresh or not (codecs stores float16 descriptors).
        return codecs.decode_references(payload), self.store.metadata(ref_id)

    def locate(self, mesh_id: str, request: LocateInput) -> LocateRecord:
        """``world_from_object`` of ``mesh_id`` from one camera frame (``perception.locate``).

        InvalidInput for a malformed frame; FailedPrecondition "no reliable pose: ..." when
        the object is not found with confidence.
        """
        from ..model_builder.camera import Intrinsics
        from . import inputs
        from .locate import locate

        rgb = inputs.decode_image(request.image)
        h, w = rgb.shape[:2]
        k = dict(request.intrinsics)
        if k.get("width", 0) not in (0, w) or k.get("height", 0) not in (0, h):
            raise InvalidInput(
                f"intrinsics are for {k.get('width')}x{k.get('height')} px, the image is {w}x{h}"
            )
        k["width"], k["height"] = w, h
        intr = Intrinsics(**k)
        world_from_camera = check_pose(request.world_from_camera, name="world_from_camera")
        depth = (
            None
            if not request.depth
            else inputs.decode_depth(request.depth, (h, w), request.depth_scale)
        )
        mask = None if not request.mask else inputs.decode_mask(request.mask, (h, w))
        reference_set, ref = self.references(mesh_id)
        found = locate(rgb, intr, world_from_camera, reference_set, depth=depth, mask=mask)
        return LocateRecord(mesh_id, found, ref)
