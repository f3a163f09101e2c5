"""The repository stands on its own: no tracked file reads or cites a file outside it (the
workspace's shared folder, a design document or notes that are not in the repository), and
``sqgrasp bench`` gives the benchmarks the import path that running one by its path gives."""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

import pytest

from sqgrasp import cli

ROOT = Path(__file__).resolve().parents[2]

# Spelled in pieces so that this file does not match itself.
_OUTSIDE = re.compile(
    "|".join(
        [
            re.escape("../" + "shared"),
            re.escape("/work/" + "shared"),
            re.escape("DESIGN" + ".md"),
            re.escape("reference" + "-notes"),
            # a path built to step out of the checkout into a sibling folder named shared
            r"parents?(\[\d+\])?(\.parent)*\s*/\s*[\"']" + "shared" + r"[\"']",
        ]
    )
)


def _tracked_text_files() -> list[Path]:
    try:
        names = subprocess.run(
            ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True
        ).stdout.split(b"\0")
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: the tracked files are unknown")
    out = []
    for raw in names:
        path = ROOT / raw.decode()
        if raw and path.is_file() and b"\0" not in path.read_bytes()[:4096]:
            out.append(path)
    return out


def test_no_tracked_file_reaches_outside_the_repository() -> None:
    found = []
    for path in _tracked_text_files():
        for n, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if _OUTSIDE.search(line):
                found.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not found, "references outside the repository:\n" + "\n".join(found)


def test_the_pattern_catches_a_path_into_a_sibling_shared_folder() -> None:
    assert _OUTSIDE.search('CHAIR = ROOT.parent / "' + 'shared" / "data"')
    assert _OUTSIDE.search("see ../" + "shared/checks")
    assert not _OUTSIDE.search('source: str  # "procedural", "shared"')


def test_bench_runs_scripts_with_their_folder_on_the_path(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "_common.py").write_text("VALUE = 7\n")
    seen = tmp_path / "seen.txt"
    (tmp_path / "bench_probe.py").write_text(
        f"from _common import VALUE\nopen({str(seen)!r}, 'w').write(str(VALUE))\n"
    )
    monkeypatch.setattr(cli, "BENCH_DIR", tmp_path)
    before = list(sys.path)
    assert cli.cmd_bench(argparse.Namespace(only=["probe"])) == 0
    assert seen.read_text() == "7"
    assert sys.path == before
    monkeypatch.delitem(sys.modules, "_common")  # the probe's, not the benchmarks' own
