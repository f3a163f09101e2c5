"""The compiled-kernel cache folder is named by the core's source (core._numba_cache)."""

from __future__ import annotations

from pathlib import Path

import pytest

from sqgrasp.core import _numba_cache


def test_cache_folder_follows_the_source(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "_kernel.py").write_text("x = 1\n")
    (tmp_path / "helper.py").write_text("y = 2\n")
    monkeypatch.setattr(_numba_cache, "_PACKAGE", tmp_path)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    first = _numba_cache.cache_dir()
    assert Path(first).parent == tmp_path / "cache"
    assert _numba_cache.cache_dir() == first  # same source, same folder
    (tmp_path / "helper.py").write_text("y = 3\n")  # a helper another kernel inlines
    second = _numba_cache.cache_dir()
    assert second != first and Path(second).parent == tmp_path / "cache"


def test_a_child_process_does_not_nest_the_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "_kernel.py").write_text("x = 1\n")
    monkeypatch.setattr(_numba_cache, "_PACKAGE", tmp_path)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    mine = _numba_cache.cache_dir()
    assert Path(mine).parent == tmp_path / "__pycache__"
    monkeypatch.setenv("NUMBA_CACHE_DIR", mine)  # what configure() leaves for a child process
    assert _numba_cache.cache_dir() == mine
