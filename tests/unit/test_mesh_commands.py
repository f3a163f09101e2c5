"""The ``sqgrasp`` mesh commands print the JSON shapes issue 2 fixes, reuse the store, and fail clearly."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from sqgrasp.cli import main
from sqgrasp.core.shapes import box_mesh
from sqgrasp.core.transforms import matrix_from_pq

RES = "32"  # small grid: the shapes and the plumbing are under test here, not MP fidelity


@pytest.fixture(scope="module")
def box_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 0.5 x 0.3 x 0.06 m board: its thin axis fits the Spot gripper's 0.09 m opening."""
    path = tmp_path_factory.mktemp("mesh") / "board.obj"
    box_mesh([0.5, 0.3, 0.06]).export(path)
    return path


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:
    assert main(list(argv)) == 0
    return json.loads(capsys.readouterr().out)


def _is_unit_quaternion(q: list[float]) -> bool:
    return len(q) == 4 and abs(np.linalg.norm(q) - 1.0) < 1e-6


def test_decompose_plan_query_shapes(
    box_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    store = str(tmp_path / "store")
    d = _run(capsys, "decompose", str(box_file), "--resolution", RES, "--store", store, "--json")
    assert d["seconds"] >= 0 and len(d["superquadrics"]) >= 1
    for sq in d["superquadrics"]:
        assert set(sq) >= {"epsilon", "scale", "position", "orientation"}
        assert len(sq["epsilon"]) == 2 and len(sq["scale"]) == 3 and len(sq["position"]) == 3
        assert _is_unit_quaternion(sq["orientation"])
    # One box -> one SQ spanning it: semi-axes sorted match the half extents within 2 voxels.
    big = max(d["superquadrics"], key=lambda s: np.prod(s["scale"]))
    np.testing.assert_allclose(sorted(big["scale"]), [0.03, 0.15, 0.25], atol=0.03)

    p = _run(
        capsys,
        "plan",
        str(box_file),
        "--resolution",
        RES,
        "--store",
        store,
        "--gripper",
        "spot",
        "--json",
    )
    assert p["candidates"] == len(p["grasps"]) > 0
    valid = [g for g in p["grasps"] if g["valid"]]
    assert valid, "a thin board must have valid Spot grasps"
    for g in p["grasps"]:
        assert len(g["position"]) == 3 and _is_unit_quaternion(g["orientation"])
        assert isinstance(g["superquadric"], int) and g["superquadric"] >= 0
        assert (g["reason"] == "ok") == g["valid"]

    # Query from a pose 0.4 m above the board looking down: the first answer is a valid grasp.
    pose = "0 0 0.4 0 0 0.7071067811865476 0.7071067811865476"
    q = _run(
        capsys,
        "query",
        str(box_file),
        "--resolution",
        RES,
        "--store",
        store,
        "--gripper-pose",
        pose,
        "--k",
        "3",
        "--json",
    )
    assert 1 <= len(q["grasps"]) <= 3
    dists = [g["translation_distance"] for g in q["grasps"]]
    assert all(
        set(g)
        >= {
            "position",
            "orientation",
            "superquadric",
            "translation_distance",
            "rotation_distance_deg",
        }
        for g in q["grasps"]
    )
    gripper = matrix_from_pq([0, 0, 0.4], [0, 0, 0.7071067811865476, 0.7071067811865476])
    for g, dist in zip(q["grasps"], dists, strict=True):
        assert dist == pytest.approx(
            np.linalg.norm(np.array(g["position"]) - gripper[:3, 3]), abs=1e-9
        )
        assert 0.0 <= g["rotation_distance_deg"] <= 180.0
    valid_positions = {tuple(np.round(g["position"], 9)) for g in valid}
    assert all(tuple(np.round(g["position"], 9)) in valid_positions for g in q["grasps"])


def test_same_input_same_output(
    box_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    runs = [
        _run(
            capsys,
            "decompose",
            str(box_file),
            "--resolution",
            RES,
            "--store",
            str(tmp_path / f"s{i}"),
            "--json",
        )["superquadrics"]
        for i in range(2)
    ]
    assert runs[0] == runs[1]


def test_store_is_reused(
    box_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    store = str(tmp_path / "store")
    first = _run(capsys, "plan", str(box_file), "--resolution", RES, "--store", store, "--json")
    files = sorted(p.name for p in Path(store).rglob("*") if p.is_file())
    second = _run(capsys, "plan", str(box_file), "--resolution", RES, "--store", store, "--json")
    assert second["grasp_set_id"] == first["grasp_set_id"] and second["grasps"] == first["grasps"]
    assert (
        sorted(p.name for p in Path(store).rglob("*") if p.is_file()) == files
    )  # nothing new computed


def test_bad_mesh_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    assert main(["decompose", str(bad), "--store", str(tmp_path / "s"), "--json"]) == 2
    err = capsys.readouterr().err
    assert "non-finite" in err
    assert not any(p.is_file() for p in (tmp_path / "s").rglob("*"))  # nothing stored


def test_bad_pose_is_a_clear_error(
    box_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for pose, fragment in (
        ("1 2 3", "7 numbers"),
        ("1e308 0 0 1 0 0 0", "pose.position.x: 1e+308 m is beyond"),
        ("0 0 0.4 0 0 1 1", "pose.orientation: expected a unit quaternion"),
        ("0 0 0.4 0 0 2 1", "pose.orientation: expected a unit quaternion"),
        ("0 0 0.4 0 0 0 0", "pose.orientation: expected a unit quaternion"),
    ):
        with pytest.raises(SystemExit) as exit_:
            main(["query", str(box_file), "--store", str(tmp_path / "s"), "--gripper-pose", pose])
        err = capsys.readouterr().err
        assert exit_.value.code == 2 and "--gripper-pose" in err and fragment in err, err
    assert not (tmp_path / "s").exists()  # refused before anything was stored


def test_a_big_mesh_is_a_job_the_command_waits_for_with_progress(
    box_file: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Over the inline face limit the engine makes each step a job; the commands run it in
    this process, print plain progress lines on a non-terminal stderr and answer the result
    (the bug: decompose crashed on a JobRecord, query said "query again" for ever)."""
    monkeypatch.setenv("SQ_INLINE_FACE_LIMIT", "1")  # the 12-face board counts as big
    store = str(tmp_path / "store")
    common = ["--resolution", RES, "--store", store, "--json"]
    d = _run(capsys, "decompose", str(box_file), *common)
    assert d["count"] == len(d["superquadrics"]) >= 1
    q = main(["query", str(box_file), *common, "--gripper-pose", "0 0 0.4 0 0 0.7071068 0.7071068"])
    out = capsys.readouterr()
    assert q == 0 and json.loads(out.out)["grasps"], out.err
    lines = [ln for ln in out.err.splitlines() if ln.startswith("plan: ")]
    assert lines and "succeeded" in lines[-1] and "100.0%" in lines[-1], out.err
    assert len(lines) <= 25  # bounded: a line per message or per 10 %


def test_up_axis_turns_the_mesh_into_the_object_frame(
    box_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The board is 0.5 x 0.3 x 0.06 m along the file's x, y, z; with up axis x its 0.5 m
    side becomes the object frame's z. The frame is recorded in the mesh's metadata."""
    store = str(tmp_path / "s")
    d = _run(
        capsys,
        "decompose",
        str(box_file),
        "--up-axis",
        "x",
        "--resolution",
        RES,
        "--store",
        store,
        "--json",
    )
    big = max(d["superquadrics"], key=lambda s: np.prod(s["scale"]))
    from sqgrasp.core.transforms import matrix_from_quat_wxyz

    r = matrix_from_quat_wxyz(big["orientation"])
    extent = np.abs(r) @ np.asarray(big["scale"])  # half extents along the object axes
    np.testing.assert_allclose(extent, [0.03, 0.15, 0.25], atol=0.03)
    from sqgrasp.engine import create_engine
    from sqgrasp.settings import load_settings

    meta = create_engine(load_settings(store=store)).store.metadata(d["mesh_id"])
    assert meta["params"]["up_axis"] == "x"
    np.testing.assert_allclose(
        np.asarray(meta["params"]["object_from_mesh"])[:3, :3], [[0, 0, -1], [0, 1, 0], [1, 0, 0]]
    )


def test_scale_is_honoured(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "board_mm.stl"
    trimesh.Trimesh(
        box_mesh([500.0, 300.0, 60.0]).vertices, box_mesh([500.0, 300.0, 60.0]).faces
    ).export(path)
    d = _run(
        capsys,
        "decompose",
        str(path),
        "--scale",
        "0.001",
        "--resolution",
        RES,
        "--store",
        str(tmp_path / "s"),
        "--json",
    )
    big = max(d["superquadrics"], key=lambda s: np.prod(s["scale"]))
    np.testing.assert_allclose(sorted(big["scale"]), [0.03, 0.15, 0.25], atol=0.03)


def test_query_with_no_valid_grasp_says_why(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A 0.4 m cube is wider than the Spot gripper's 0.09 m opening on every side: the query
    answers no grasp and the text says why (the plan's refusals), not an empty list alone."""
    cube = tmp_path / "cube.obj"
    box_mesh([0.4, 0.4, 0.4]).export(cube)
    argv = ["query", str(cube), "--resolution", RES, "--store", str(tmp_path / "s")]
    argv += ["--gripper-pose", "0 0 0.8 0 0 0.7071068 0.7071068"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.startswith("0 nearest grasps")
    assert "no valid grasp on this mesh for the spot gripper: all " in out
    assert "candidates were refused (" in out and "sqgrasp plan" in out
    assert main([*argv, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["grasps"] == []
