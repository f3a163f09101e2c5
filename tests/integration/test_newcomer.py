"""A newcomer's first hour, verbatim: ``make run``, then every command it prints, then every
``bash`` block of the README, each as written, all exiting 0.

``make run`` runs in the background on free ports and a temporary store (``SQ_HTTP_PORT``,
``SQ_GRPC_PORT``, ``SQ_STORE``: the demo's own knobs); the commands it prints are copied from
its output and run with ``bash`` as printed (the ``browser:`` line is fetched). The README's
``bash`` blocks run from the repository root on another temporary store, except ``make run``
(the run above) and ``make test`` (this suite). Synopses and templates are ``text`` blocks.
Bounded: each command has a time limit, and the server is stopped at the end.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from browser_kit import free_port

pytestmark = [pytest.mark.integration, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
SELF_RUN = {"make run", "make test"}  # run above / the suite that runs this test
OUTPUTS = [ROOT / "eval-out"]  # what README blocks write into the checkout


def readme_bash_blocks() -> list[str]:
    return re.findall(r"```bash\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)


def _run(cmd: str, env: dict[str, str], timeout_s: float = 300) -> subprocess.CompletedProcess[str]:
    done = subprocess.run(
        ["bash", "-euo", "pipefail", "-c", cmd],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )
    assert done.returncode == 0, (
        f"{cmd}\nexit {done.returncode}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    )
    return done


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[list[str], dict[str, str]]]:
    """``make run`` serving in the background: the command lines it printed, and its env."""
    tmp = tmp_path_factory.mktemp("newcomer")
    env = {
        **os.environ,
        "SQ_HTTP_PORT": str(free_port()),
        "SQ_GRPC_PORT": str(free_port()),
        "SQ_STORE": str(tmp / "demo-store"),
    }
    log = tmp / "make-run.log"
    with log.open("w") as out:
        proc = subprocess.Popen(
            ["make", "run"], cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT, text=True,
            start_new_session=True,  # its own process group: stopped as one below
        )  # fmt: skip
    try:
        deadline = time.monotonic() + 900  # set-up, kernels, decompose, plan, query on 2 cores
        while "Ctrl-C stops the server." not in log.read_text():
            assert proc.poll() is None, log.read_text()
            assert time.monotonic() < deadline, log.read_text()
            time.sleep(0.5)
        text = log.read_text()
        printed = text.split("In another shell:\n", 1)[1].split("Ctrl-C stops the server.", 1)[0]
        url = f"http://127.0.0.1:{env['SQ_HTTP_PORT']}/readyz"
        while True:
            try:
                if httpx.get(url, timeout=2).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.3)
        # the summary the demo prints before serving: all three steps answered, with progress
        assert re.search(r"\d+ superquadrics, voxel IoU", text), text
        assert re.search(r"\d+ valid of \d+ candidates", text) and "nearest grasps" in text, text
        assert "decompose: 100.0% succeeded" in text, text
        yield [ln for ln in printed.splitlines() if ln.strip()], env
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


def test_the_printed_commands_run_verbatim(demo: tuple[list[str], dict[str, str]]) -> None:
    lines, env = demo
    assert len(lines) == 8, lines
    assert not any("<" in ln and ">" in ln.split("<", 1)[1] for ln in lines), "placeholder left"
    mesh_id = re.search(r"mesh:sha256:[0-9a-f]{64}", "\n".join(lines)).group(0)
    for line in lines:
        if line.startswith("browser: "):
            page = httpx.get(line.removeprefix("browser: "), timeout=10)
            assert page.status_code == 200 and '<canvas id="view">' in page.text, page.text
            # three.js, which make run's set-up installed with npm, from the same server
            base = line.removeprefix("browser: ").split("/viewer", 1)[0]
            three = httpx.get(f"{base}/viewer/vendor/three.module.js", timeout=10)
            assert three.status_code == 200 and "WebGLRenderer" in three.text
            continue
        assert line.startswith(("curl -fsS ", "/")), f"not absolute / not curl -fsS: {line}"
        out = _run(line, env).stdout
        if line.startswith("curl"):
            body = json.loads(out)
            if "/v1/meshes" in line:  # the upload of the printed path gives the same chair
                assert body["meshId"] == mesh_id and isinstance(body["stats"]["faces"], int)
            elif line.endswith("grasps:nearest"):
                assert len(body["grasps"]) == 3 and body["objectId"] == mesh_id
            elif line.endswith(":locate"):  # the request the locate --example line wrote
                assert body["objectId"] == mesh_id and body["inliers"] > 0, body
            else:
                assert body["summary"]["valid"] > 0
        else:
            assert ("robot" in line or "locate --example" in line) and out.strip(), out


def _runnable_blocks() -> list[str]:
    return [b for b in readme_bash_blocks() if b.strip() not in SELF_RUN]


def test_the_readme_sets_up_with_make_run_and_make_test() -> None:
    assert [b.strip() for b in readme_bash_blocks() if b.strip() in SELF_RUN] == sorted(SELF_RUN)


@pytest.mark.parametrize("block", _runnable_blocks(), ids=lambda b: b.splitlines()[0][:40])
def test_every_readme_bash_block_runs(
    block: str, demo: tuple[list[str], dict[str, str]], tmp_path: Path
) -> None:
    """Each block verbatim (the demo is up meanwhile, as a newcomer's would be). Outputs it
    writes into the checkout (eval-out/, git-ignored) are removed afterwards."""
    created = [p for p in OUTPUTS if not p.exists()]
    env = {**os.environ, "SQ_STORE": str(tmp_path / "store")}
    try:
        out = _run(block, env, timeout_s=600)
    finally:
        for p in created:
            shutil.rmtree(p, ignore_errors=True)
    assert out.stdout.strip(), block
