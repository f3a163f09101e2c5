"""Artifact store in a local directory (the default, embedded mode).

Layout: ``<root>/<kind>/<hex[:2]>/<hex>/{payload.bin, meta.json}``. An artifact is written
into a fresh temporary directory next to its final place and committed with one
``os.rename`` of the directory: the rename is atomic, and it fails if the target already
exists, which is the put-if-absent. A reader therefore sees all of an artifact or nothing,
and two processes writing the same id never mix their files.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
import uuid
from pathlib import Path
from typing import Any

from .base import HARD_MAX_ARTIFACT_BYTES, ArtifactStore
from .keys import parse_id

log = logging.getLogger(__name__)

PAYLOAD = "payload.bin"
META = "meta.json"


class LocalStore(ArtifactStore):
    def __init__(
        self, root: str | os.PathLike[str], max_artifact_bytes: int = HARD_MAX_ARTIFACT_BYTES
    ) -> None:
        super().__init__(max_artifact_bytes)
        self.root = Path(root).expanduser().resolve()
        self.root.mkdir(parents=True, exist_ok=True)

    @property
    def url(self) -> str:
        return str(self.root)

    def path_of(self, artifact_id: str) -> Path:
        """The artifact's directory (exists only once committed)."""
        kind, hexd = parse_id(artifact_id)
        return self.root / kind / hexd[:2] / hexd

    def ping(self) -> bool:
        try:
            with tempfile.NamedTemporaryFile(dir=self.root, prefix=".ping-"):
                pass
            return True
        except OSError:
            return False

    def _read_meta(self, artifact_id: str) -> dict[str, Any] | None:
        try:
            with open(self.path_of(artifact_id) / META, "rb") as fh:
                meta: dict[str, Any] = json.loads(fh.read())
                return meta
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as err:
            # An unreadable metadata file is as good as missing: drop it so it is recomputed.
            log.warning("dropping artifact %s with unreadable metadata: %s", artifact_id, err)
            self._delete(artifact_id)
            return None

    def _read(self, artifact_id: str) -> tuple[bytes, dict[str, Any]] | None:
        meta = self._read_meta(artifact_id)
        if meta is None:
            return None
        try:
            with open(self.path_of(artifact_id) / PAYLOAD, "rb") as fh:
                payload = fh.read(HARD_MAX_ARTIFACT_BYTES + 1)
        except FileNotFoundError:
            payload = b""  # metadata without payload: the hash check reports it corrupt
        return payload, meta

    def _write_if_absent(self, artifact_id: str, payload: bytes, meta: dict[str, Any]) -> bool:
        final = self.path_of(artifact_id)
        if (final / META).exists():
            return False
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name[:8]}-tmp-"))
        try:
            for name, data in (
                (PAYLOAD, payload),
                (META, json.dumps(meta, sort_keys=True).encode()),
            ):
                with open(tmp / name, "wb") as fh:
                    fh.write(data)
                    fh.flush()
                    os.fsync(fh.fileno())
            try:
                os.rename(tmp, final)
            except OSError:
                # Target exists (another writer committed first; ENOTEMPTY/EEXIST): keep theirs.
                if final.exists():
                    return False
                raise
            return True
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)

    def _delete(self, artifact_id: str) -> None:
        final = self.path_of(artifact_id)
        # Rename out of the way first so readers never see a half-deleted artifact.
        trash = final.parent / f".{final.name[:8]}-del-{uuid.uuid4().hex[:8]}"
        try:
            os.rename(final, trash)
        except FileNotFoundError:
            return
        shutil.rmtree(trash, ignore_errors=True)
