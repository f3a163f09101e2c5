"""The comments of the ``.proto`` files, by message and field name: the REST schema's docs.

The protos are the one place where frames, units and quaternion order are written down;
``protogen`` keeps their comments in a descriptor set, and :func:`comment` hands them to the
generated pydantic models (so OpenAPI says what the proto says).
"""

from __future__ import annotations

import functools
from typing import Any

from google.protobuf import descriptor_pb2

from ..protogen import DESCRIPTOR_SET

# FileDescriptorProto field numbers used in source-code-info paths.
_MESSAGE_TYPE, _NESTED_TYPE, _FIELD = 4, 3, 2


def _name_paths(
    msgs: Any, path: tuple[int, ...], prefix: str, out: dict[tuple[int, ...], str]
) -> None:
    """Fill ``out``: source-code-info path of each message and field -> its full name."""
    for i, m in enumerate(msgs):
        mpath, mname = (*path, i), f"{prefix}.{m.name}"
        out[mpath] = mname
        for j, fld in enumerate(m.field):
            out[(*mpath, _FIELD, j)] = f"{mname}.{fld.name}"
        _name_paths(m.nested_type, (*mpath, _NESTED_TYPE), mname, out)


@functools.cache
def _comments() -> dict[str, str]:
    """Full proto name (``superq.v1.Pose`` or ``superq.v1.Pose.position``) -> its comment."""
    if not DESCRIPTOR_SET.exists():  # stubs from an install without the proto tree
        return {}
    files = descriptor_pb2.FileDescriptorSet.FromString(DESCRIPTOR_SET.read_bytes())
    out: dict[str, str] = {}
    for f in files.file:
        names: dict[tuple[int, ...], str] = {}
        _name_paths(f.message_type, (_MESSAGE_TYPE,), f.package, names)
        for loc in f.source_code_info.location:
            name = names.get(tuple(loc.path))
            text = " ".join(
                line.strip()
                for part in (loc.leading_comments, loc.trailing_comments)
                for line in part.splitlines()
                if line.strip()
            )
            if name and text:
                out[name] = text
    return out


def comment(full_name: str) -> str | None:
    """The proto comment of a message or field (``superq.v1.Pose.position``), or None."""
    return _comments().get(full_name)
