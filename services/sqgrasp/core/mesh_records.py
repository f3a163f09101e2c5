"""Is a text mesh file whole? Record checks trimesh does not make.

trimesh parses a truncated OBJ, OFF or ASCII PLY without complaint: it keeps the records
it could read and drops the rest (a file cut at 90% gave 49 of 72 faces), so a broken
upload would be stored as a different object. These checks refuse a file that

- OBJ: has a vertex record with fewer than 3 coordinates, a face with fewer than 3
  vertices, an index that is not an integer or points past the vertices;
- OFF / ASCII PLY: holds fewer vertex or face records than its header declares, or a
  record with fewer values than it says.

An OBJ has no counts, so its last ``v`` or ``f`` record must end with a newline: a cut
between two digits of the last index would otherwise still look like a whole record. A cut
that falls exactly between two lines cannot be told from a shorter file. Binary PLY and STL
carry lengths that trimesh checks itself.
"""

from __future__ import annotations

from .errors import InvalidInput


def _fields(line: bytes) -> list[bytes]:
    return line.split(b"#", 1)[0].split()


def check_obj(data: bytes) -> None:
    """InvalidInput naming the first incomplete or inconsistent OBJ record (1-based line)."""
    n_vertices = 0
    faces: list[tuple[int, list[bytes]]] = []
    lines = data.splitlines()
    if lines and not data.rstrip(b" \t").endswith((b"\n", b"\r")):
        tail = _fields(lines[-1])[:1]
        if tail in ([b"v"], [b"f"]):
            raise InvalidInput(
                f"OBJ line {len(lines)}: the file ends mid-record (no newline after the last "
                f"{'vertex' if tail == [b'v'] else 'face'}; truncated file?)"
            )
    for no, line in enumerate(lines, 1):
        head = line[:2]
        if head in (b"v ", b"v\t") or line.rstrip() == b"v":
            parts = _fields(line)
            try:
                [float(p) for p in parts[1:4]]
            except ValueError:
                raise InvalidInput(f"OBJ line {no}: vertex with a non-numeric coordinate") from None
            if len(parts) < 4:
                raise InvalidInput(
                    f"OBJ line {no}: vertex with {len(parts) - 1} coordinates (truncated file?)"
                )
            n_vertices += 1
        elif head in (b"f ", b"f\t") or line.rstrip() == b"f":
            parts = _fields(line)[1:]
            if len(parts) < 3:
                raise InvalidInput(
                    f"OBJ line {no}: face with {len(parts)} vertices (truncated file?)"
                )
            faces.append((no, parts))
    for no, parts in faces:
        for p in parts:
            try:
                i = int(p.split(b"/", 1)[0])
            except ValueError:
                raise InvalidInput(f"OBJ line {no}: face index {p!r} is not an integer") from None
            if i == 0 or i > n_vertices or i < -n_vertices:
                raise InvalidInput(
                    f"OBJ line {no}: face index {i} outside the {n_vertices} vertices "
                    f"(truncated file?)"
                )


def _body_records(lines: list[bytes], start: int, what: str) -> list[list[bytes]]:
    records = [f for f in (_fields(line) for line in lines[start:]) if f]
    if not records:
        raise InvalidInput(f"{what}: no records after the header")
    return records


def _check_counted(
    records: list[list[bytes]], n_vertices: int, n_faces: int, what: str, first_value: int
) -> None:
    """Vertex records then face records (each ``k i1 .. ik``), as OFF and ASCII PLY lay
    them out; ``first_value`` is how many values a vertex record needs."""
    if len(records) < n_vertices + n_faces:
        raise InvalidInput(
            f"{what}: the header declares {n_vertices} vertices and {n_faces} faces, the file "
            f"holds {len(records)} records (truncated file?)"
        )
    for i, rec in enumerate(records[:n_vertices]):
        if len(rec) < first_value:
            raise InvalidInput(f"{what}: vertex {i} has {len(rec)} values (truncated file?)")
    for i, rec in enumerate(records[n_vertices : n_vertices + n_faces]):
        try:
            k = int(rec[0])
        except ValueError:
            raise InvalidInput(f"{what}: face {i} does not start with its vertex count") from None
        if len(rec) < k + 1:
            raise InvalidInput(
                f"{what}: face {i} says {k} vertices and lists {len(rec) - 1} (truncated file?)"
            )


def check_off(data: bytes) -> None:
    lines = data.splitlines()
    heads = [(i, f) for i, f in ((i, _fields(line)) for i, line in enumerate(lines)) if f]
    if not heads or not heads[0][1][0].endswith(b"OFF"):
        raise InvalidInput("OFF file does not start with 'OFF'")
    i, first = heads[0]
    counts = first[1:] if len(first) > 1 else (heads[1][1] if len(heads) > 1 else [])
    start = i + 1 if len(first) > 1 else (heads[1][0] + 1 if len(heads) > 1 else len(lines))
    try:
        n_vertices, n_faces = int(counts[0]), int(counts[1])
    except (IndexError, ValueError):
        raise InvalidInput("OFF header lacks its vertex and face counts") from None
    _check_counted(_body_records(lines, start, "OFF"), n_vertices, n_faces, "OFF", 3)


def check_ply(data: bytes) -> None:
    """ASCII PLY only (binary PLY lengths are checked by trimesh)."""
    end = data.find(b"end_header")
    if end < 0:
        raise InvalidInput("PLY file has no end_header (truncated file?)")
    header = data[:end].splitlines()
    if not any(h.startswith(b"format ascii") for h in header):
        return
    counts: dict[bytes, int] = {}
    vertex_props = 0
    current = b""
    for h in header:
        parts = h.split()
        if parts[:1] == [b"element"] and len(parts) >= 3:
            current = parts[1]
            counts[current] = int(parts[2])
        elif parts[:1] == [b"property"] and current == b"vertex":
            vertex_props += 1
    if list(counts)[:2] != [b"vertex", b"face"]:
        return  # another element layout: trimesh's own parsing decides
    body = data[end:].split(b"\n", 1)[1] if b"\n" in data[end:] else b""
    records = _body_records(body.splitlines(), 0, "PLY")
    _check_counted(records, counts[b"vertex"], counts[b"face"], "PLY", max(3, vertex_props))


CHECKS = {"obj": check_obj, "off": check_off, "ply": check_ply}


def check_complete(data: bytes, file_type: str) -> None:
    """Run the record check of ``file_type`` (no-op for formats without one)."""
    check = CHECKS.get(file_type)
    if check is not None:
        check(data)
