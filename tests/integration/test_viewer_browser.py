"""The viewer and the API docs in a real headless Chromium, against ``sqgrasp serve``.

The shared chair6 (y-up file, uploaded with ``up_axis=y``) is planned through REST; the page
must report the same counts of superquadrics and valid/rejected grasps through its JS hook
(``window.sqgraspViewer``), draw the grasps in the legend's colours, name a grasp's rejection
reason in its tooltip (three.js picks the outline under the pointer), and follow the gripper
poses a gRPC client streams. three.js runs on WebGL 2 from SwiftShader (no GPU). ``/docs`` and
``/redoc`` must render every operation from the packaged assets (the browser has no network).
Set ``SQ_SCREENSHOT_DIR`` to keep the screenshots (docs/ holds the committed ones).
"""

from __future__ import annotations

import math
import os
import re
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import grpc
import httpx
import numpy as np
import pytest
from browser_kit import Server, canvas_pixels, chromium, count_colour, serve, upload_mesh, wait_for
from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.by import By

from superq.v1 import common_pb2, grasp_planner_pb2, grasp_planner_pb2_grpc

pytestmark = [pytest.mark.integration, pytest.mark.slow]

# object_from_gripper poses in front of the upright chair (its front is +y), at seat height,
# the gripper's approach axis (+x) turned to -y: facing the chair.
FACING = (math.sqrt(0.5), 0.0, 0.0, -math.sqrt(0.5))
PUSHED = [(0.0, 0.55, 0.05), (0.1, 0.5, 0.1), (-0.1, 0.45, 0.15)]


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    tmp = tmp_path_factory.mktemp("viewer-browser")
    with serve(tmp / "store", tmp / "serve.log") as s:
        yield s


@pytest.fixture(scope="module")
def chair(server: Server, chair6_path: Path) -> dict[str, Any]:
    """chair6 uploaded upright and planned: its id, SQ count and the plan's candidates."""
    with httpx.Client(base_url=server.http, timeout=120) as c:
        up = upload_mesh(c, chair6_path, "mp-chair6.obj", up_axis="y")
        mesh_id = up["meshId"]
        plan = c.post(f"/v1/objects/{mesh_id}/grasps", json={"includeCandidates": True})
        assert plan.status_code == 200, plan.text
        sq_set = c.get(f"/v1/meshes/{mesh_id}/superquadrics").json()
        sqs = sq_set["superquadrics"]
    cands = plan.json()["candidates"]
    return {
        "id": mesh_id,
        "sqs": len(sqs),
        "coverage": sq_set["coverage"],
        "valid": sum(1 for g in cands if g["valid"]),
        "rejected": sum(1 for g in cands if not g["valid"]),
        "bounds": up["stats"],
    }


@pytest.fixture(scope="module")
def page(server: Server, chair: dict[str, Any]) -> Iterator[Any]:
    # Without three.js installed the page is a 503 that says what to run: show that, not a
    # time-out.
    first = httpx.get(f"{server.http}/viewer", timeout=10)
    assert first.status_code == 200, first.text
    with chromium() as driver:
        driver.get(f"{server.http}/viewer?object={chair['id']}")
        wait_for(driver, "window.sqgraspViewer && window.sqgraspViewer.state.phase === 'ready'",
                 120, "the viewer to load the chair")  # fmt: skip
        yield driver


def _keep(driver: Any, name: str) -> None:
    out = os.environ.get("SQ_SCREENSHOT_DIR")
    if out:
        Path(out).mkdir(parents=True, exist_ok=True)
        driver.get_screenshot_as_file(str(Path(out) / name))


def test_the_chair_is_upright(chair: dict[str, Any]) -> None:
    """chair6 is 0.87 m tall along the file's y; uploaded with up_axis=y, that is z."""
    lo, hi = chair["bounds"]["boundsMin"], chair["bounds"]["boundsMax"]
    assert hi["z"] - lo["z"] == pytest.approx(0.87, abs=0.01)
    assert hi["y"] - lo["y"] < 0.4


def test_the_page_reports_what_the_api_planned(page: Any, chair: dict[str, Any]) -> None:
    state = page.execute_script("return window.sqgraspViewer.state;")
    assert state["superquadrics"] == chair["sqs"] > 0
    cov = chair["coverage"]  # the decomposition's coverage, as the page shows it
    assert state["surfaceCoverage"] == pytest.approx(cov["surface"]) and cov["surface"] > 0.95
    assert state["uncoveredParts"] == len(cov.get("uncoveredParts", []))
    assert (state["valid"], state["rejected"]) == (chair["valid"], chair["rejected"])
    assert state["valid"] > 0 and state["rejected"] > 0 and state["error"] is None
    assert state["renderer"].startswith("three.js r") and state["webgl2"] is True
    assert state["scaleBar"]["metres"] > 0 and 20 < state["scaleBar"]["pixels"] <= 140
    triad = page.find_element(By.ID, "triad").get_attribute("innerHTML")
    assert triad.count("<line") == 3 and all(f">{a}</text>" in triad for a in "xyz")


def test_the_grasps_are_drawn_in_the_legends_colours(page: Any) -> None:
    colours = page.execute_script("return window.sqgraspViewer.colors;")
    # the legend's swatches are the colours the layers are drawn with
    legend = page.execute_script(
        "return ['show-valid', 'show-invalid'].map((id) => getComputedStyle("
        "document.getElementById(id).nextElementSibling).backgroundColor);"
    )
    assert legend == [f"rgb({', '.join(map(str, colours[k]))})" for k in ("valid", "invalid")]
    px = canvas_pixels(page)
    assert px.std() > 10, "blank canvas"
    assert count_colour(px, colours["valid"]) > 50
    assert count_colour(px, [0, 0, 0], tol=8) < 20, "black grasps (NaN colours)"
    assert count_colour(px, colours["invalid"]) == 0  # hidden by default
    _keep(page, "viewer-chair6-valid.png")
    page.find_element(By.ID, "show-invalid").click()
    page.find_element(By.ID, "show-valid").click()
    px = canvas_pixels(page)
    assert count_colour(px, colours["invalid"]) > 50 and count_colour(px, colours["valid"]) == 0
    _keep(page, "viewer-chair6-rejected.png")
    page.find_element(By.ID, "show-valid").click()


def test_a_grasps_tooltip_names_its_rejection_reason(page: Any, chair: dict[str, Any]) -> None:
    canvas = page.find_element(By.ID, "view")
    size = canvas.size
    for i in range(chair["valid"] + chair["rejected"]):
        at = page.execute_script(f"return window.sqgraspViewer.candidatePixel({i});")
        if (
            not at["valid"]
            and 20 < at["x"] < size["width"] - 20
            and 20 < at["y"] < size["height"] - 20
        ):
            break
    else:
        pytest.fail("no rejected grasp drawn inside the canvas")
    ActionChains(page).move_to_element_with_offset(
        canvas, int(at["x"] - size["width"] / 2), int(at["y"] - size["height"] / 2)
    ).perform()
    text = wait_for(page, "window.sqgraspViewer.state.tooltip", 10, "the tooltip")
    shown = int(re.match(r"grasp (\d+) on SQ", text).group(1))
    named = page.execute_script(f"return window.sqgraspViewer.candidatePixel({shown});")
    assert f"reason: {named['reason']}" in text and named["reason"]
    assert page.find_element(By.ID, "tooltip").is_displayed()


def test_streamed_gripper_poses_update_the_page(
    page: Any, server: Server, chair: dict[str, Any]
) -> None:
    before = page.execute_script("return window.sqgraspViewer.state.liveEvents;")
    colours = page.execute_script("return window.sqgraspViewer.colors;")

    def requests() -> Iterator[grasp_planner_pb2.NearestGraspsRequest]:
        for seq, (x, y, z) in enumerate(PUSHED):
            pose = common_pb2.Pose(
                position=common_pb2.Vector3(x=x, y=y, z=z),
                orientation=common_pb2.Quaternion(
                    w=FACING[0], x=FACING[1], y=FACING[2], z=FACING[3]
                ),
            )
            yield grasp_planner_pb2.NearestGraspsRequest(
                object_id=chair["id"], gripper_pose=pose, k=3, seq=seq
            )
            time.sleep(0.3)  # a slow stream: the page sees each pose

    with grpc.insecure_channel(server.grpc) as ch:
        answers = list(
            grasp_planner_pb2_grpc.GraspPlannerStub(ch).StreamNearestGrasps(requests(), timeout=60)
        )
    assert [a.seq for a in answers] == [0, 1, 2] and all(len(a.grasps) == 3 for a in answers)
    wait_for(page, f"window.sqgraspViewer.state.liveEvents > {before} && "
             f"Math.abs(window.sqgraspViewer.state.liveGripperPose.position.z - {PUSHED[-1][2]}) < 1e-9",
             20, "the last streamed pose")  # fmt: skip
    state = page.execute_script("return window.sqgraspViewer.state;")
    p = state["liveGripperPose"]["position"]
    np.testing.assert_allclose([p.get("x", 0), p.get("y", 0), p["z"]], PUSHED[-1], atol=1e-9)
    assert state["liveNearest"] == 3
    px = canvas_pixels(page)
    assert (
        count_colour(px, colours["liveGripper"]) > 10
        and count_colour(px, colours["liveNearest"]) > 10
    )
    assert "live gripper" in page.find_element(By.ID, "live").text
    _keep(page, "viewer-chair6-live.png")


def test_docs_and_redoc_render_every_operation_offline(page: Any, server: Server) -> None:
    spec = httpx.get(f"{server.http}/openapi.json", timeout=10).json()
    operations = sum(len(v) for v in spec["paths"].values())
    page.get(f"{server.http}/docs")
    n = wait_for(page, f"document.querySelectorAll('.opblock').length >= {operations} && "
                 "document.querySelectorAll('.opblock').length", 60, "Swagger UI's operations")  # fmt: skip
    assert n == operations
    assert "Upload a mesh" in page.find_element(By.TAG_NAME, "body").text
    page.get(f"{server.http}/redoc")
    wait_for(page, "document.body.innerText.includes('The nearest validated grasps to a gripper pose')",
             60, "ReDoc's operations")  # fmt: skip
    scripts = page.execute_script("return [...document.scripts].map((s) => s.src).filter(Boolean);")
    assert scripts and all(s.startswith(server.http) for s in scripts)


def test_without_webgl_the_page_says_so(server: Server, chair: dict[str, Any]) -> None:
    """A browser with WebGL switched off: three.js cannot start, and the page says why
    instead of staying blank or throwing unseen."""
    with chromium(extra_flags=("--disable-webgl", "--disable-3d-apis")) as driver:
        driver.get(f"{server.http}/viewer?object={chair['id']}")
        wait_for(driver, "window.sqgraspViewer && window.sqgraspViewer.state.phase === 'error'",
                 30, "the viewer to report no WebGL")  # fmt: skip
        state = driver.execute_script("return window.sqgraspViewer.state;")
        assert "no WebGL context" in state["error"] and state["draws"] == 0
        status = driver.find_element(By.ID, "status")
        assert "WebGL" in status.text and status.get_attribute("class") == "error"
