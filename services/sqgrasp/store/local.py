"""Artifact store in a local directory (the default, embedded mode).

Layout: ``<root>/<kind>/<hex[:2]>/<hex>/{payload.bin, meta.json}``. An artifact is written
into a fresh temporary directory next to its final place and committed with one
``os.rename`` of the directory: the rename is atomic, and it fails if the target already
exists, which is the put-if-absent. A reader therefore sees all of an artifact or nothing,
and two processes writing the same id never mix their files.

The recency index (``ArtifactStore.record_use``) is a directory ``<root>/.used`` of empty
files, one per used artifact (``<kind>.<hex>``), whose mtime is the artifact's last use:
one ``utime`` per record (inline: no writer thread), safe from any number of processes, and
listing it reads only those files' metadata.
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

from ..core.errors import InvalidInput
from .base import HARD_MAX_ARTIFACT_BYTES, USE_INDEX_SIZE, ArtifactStore
from .keys import parse_id

log = logging.getLogger(__name__)

PAYLOAD = "payload.bin"
META = "meta.json"
USED_DIR = ".used"


class LocalStore(ArtifactStore):
    # A use is one utime of a small file: written inline, so it is on disk when the call
    # that recorded it returns (a CLI command that exits at once keeps it).
    USE_WRITES_QUEUED = False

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

    # --- recency index ----------------------------------------------------------------
    def _use_marker(self, artifact_id: str) -> Path:
        kind, hexd = parse_id(artifact_id)
        return self.root / USED_DIR / f"{kind}.{hexd}"

    def _write_use(self, artifact_id: str, at: float) -> None:
        marker = self._use_marker(artifact_id)
        marker.parent.mkdir(exist_ok=True)
        try:
            # Keep the later of two records (another process may have written a newer one).
            if marker.stat().st_mtime >= at:
                return
        except FileNotFoundError:
            marker.touch()
        os.utime(marker, (at, at))

    def _recent_ids(self) -> list[str]:
        try:
            entries = list(os.scandir(self.root / USED_DIR))
        except FileNotFoundError:
            return []
        dated: list[tuple[float, str]] = []
        for e in entries:
            kind, dot, hexd = e.name.partition(".")
            if not dot:
                continue
            try:
                dated.append((e.stat().st_mtime, f"{kind}:sha256:{hexd}"))
            except FileNotFoundError:  # forgotten meanwhile
                continue
        dated.sort(reverse=True)
        for _, stale in dated[USE_INDEX_SIZE:]:  # the index is bounded, as Redis's is
            self._forget_use(stale)
        return [artifact_id for _, artifact_id in dated[:USE_INDEX_SIZE]]

    def _forget_use(self, artifact_id: str) -> None:
        try:
            self._use_marker(artifact_id).unlink(missing_ok=True)
        except InvalidInput:
            pass
