"""Build the gRPC stubs from ``proto/`` (``make proto``), and on first import if missing.

Stubs go to ``services/superq/v1/*_pb2*.py`` (git-ignored) so that the generated code
imports as its proto path says: ``from superq.v1 import grasp_planner_pb2``.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

log = logging.getLogger(__name__)

SERVICES_DIR = Path(__file__).resolve().parents[1]
PROTO_DIR = SERVICES_DIR.parent / "proto"


#: The protos' descriptors with their comments (``--include_source_info``): the REST schema
#: takes its field descriptions from them (``sqgrasp.api.proto_docs``).
DESCRIPTOR_SET = SERVICES_DIR / "superq" / "v1" / "descriptors.binpb"


def _sources() -> list[Path]:
    return sorted(PROTO_DIR.glob("superq/**/*.proto"))


def is_stale() -> bool:
    """True when a stub is missing or older than its .proto."""
    sources = _sources()
    if not sources:  # installed without the proto tree: stubs must already be there
        return not (SERVICES_DIR / "superq" / "v1" / "grasp_planner_pb2.py").exists()
    newest = max(src.stat().st_mtime for src in sources)
    if not DESCRIPTOR_SET.exists() or DESCRIPTOR_SET.stat().st_mtime < newest:
        return True
    for src in sources:
        rel = src.relative_to(PROTO_DIR).with_suffix("")
        out = SERVICES_DIR / f"{rel}_pb2.py"
        if not out.exists() or out.stat().st_mtime < src.stat().st_mtime:
            return True
    return False


def generate() -> None:
    """Run grpc_tools.protoc over every proto (python, grpc and .pyi outputs)."""
    from grpc_tools import protoc  # build-time dependency, imported only here

    sources = _sources()
    if not sources:
        raise RuntimeError(f"no .proto files under {PROTO_DIR}")
    include = Path(protoc.__file__).parent / "_proto"
    args = [
        "protoc",
        f"-I{PROTO_DIR}",
        f"-I{include}",
        f"--python_out={SERVICES_DIR}",
        f"--grpc_python_out={SERVICES_DIR}",
        f"--pyi_out={SERVICES_DIR}",
        f"--descriptor_set_out={DESCRIPTOR_SET}",
        "--include_source_info",
        *[str(s) for s in sources],
    ]
    DESCRIPTOR_SET.parent.mkdir(parents=True, exist_ok=True)
    rc = protoc.main(args)
    if rc != 0:
        raise RuntimeError(f"protoc failed with exit code {rc}")
    for d in {(SERVICES_DIR / s.relative_to(PROTO_DIR)).parent for s in sources}:
        # Regular packages (not namespace ones) so every tool finds them.
        p = d
        while p != SERVICES_DIR:
            (p / "__init__.py").touch()
            p = p.parent
    log.info("generated gRPC stubs for %d protos", len(sources))


def ensure() -> None:
    """Generate the stubs if they are missing or stale."""
    if is_stale():
        generate()
        import importlib

        importlib.invalidate_caches()


if __name__ == "__main__":
    generate()
    sys.exit(0)
