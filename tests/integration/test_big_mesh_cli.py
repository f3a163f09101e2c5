"""A 700,000-face chair through ``sqgrasp decompose``, ``plan`` and ``query``, as processes.

Above ``inline_face_limit`` (200k faces) the engine turns each step into a job; the commands
must run those jobs themselves, show their progress (plain lines: stderr is not a terminal
here) and answer (the bug: decompose and plan crashed on a JobRecord, query said "being
planned as job ..., query again" for ever).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from sqgrasp.core.mesh_io import mesh_to_bytes
from sqgrasp.core.shapes import large_test_chair

pytestmark = [pytest.mark.integration, pytest.mark.slow]

BIN = Path(sys.executable).parent / "sqgrasp"
FACES = 700_000


def _cli(*argv: str) -> tuple[dict, str]:
    done = subprocess.run([str(BIN), *argv, "--json"], capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout), done.stderr


def _progress(stderr: str, what: str) -> list[str]:
    lines = [ln for ln in stderr.splitlines() if ln.startswith(f"{what}: ")]
    assert lines and lines[-1].startswith(f"{what}: 100.0% succeeded"), stderr
    return lines


def test_a_700k_face_mesh_goes_through_decompose_plan_and_query(
    tmp_path: Path, chair2_path: Path
) -> None:
    mesh = large_test_chair(str(chair2_path), target_faces=FACES + 3000)
    assert len(mesh.faces) >= FACES
    path = tmp_path / "chair2-700k.ply"
    path.write_bytes(mesh_to_bytes(mesh, "ply"))
    common = (str(path), "--up-axis", "y", "--store", str(tmp_path / "store"))

    d, err = _cli("decompose", *common)
    assert d["count"] == len(d["superquadrics"]) > 10
    assert len(_progress(err, "decompose")) >= 3  # several steps shown, not one final line

    p, err = _cli("plan", *common, "--gripper", "spot")
    assert p["valid"] > 0 and p["candidates"] == len(p["grasps"])
    _progress(err, "plan")

    # In front of the upright chair (+y), at mid-height, facing it.
    pose = "0 0.6 0 0.7071068 0 0 -0.7071068"
    q, err = _cli("query", *common, "--gripper-pose", pose, "--k", "3")
    assert len(q["grasps"]) == 3 and "query again" not in err
    assert "plan:" not in err  # planned above: the query is a lookup
