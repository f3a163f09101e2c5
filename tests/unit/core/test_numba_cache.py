"""The compiled-kernel cache folder is named by the kernels' source (core._numba_cache)."""

from __future__ import annotations

from pathlib import Path

import pytest

from sqgrasp.core import _numba_cache


def test_cache_folder_follows_the_kernels_source(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "_kernel.py").write_text(
        "import numba as nb\nfrom .helper import y\nfrom . import _other as o\n@nb.njit\ndef f(): return y\n"
    )
    (tmp_path / "helper.py").write_text("y = 2\n")
    (tmp_path / "_other.py").write_text("z = 2\n")
    (tmp_path / "plain.py").write_text("w = 1\n")  # no kernel, imported by none
    monkeypatch.setattr(_numba_cache, "_PACKAGE", tmp_path)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    first = _numba_cache.cache_dir()
    assert Path(first).parent == tmp_path / "cache"
    assert _numba_cache.cache_dir() == first  # same source, same folder
    (tmp_path / "plain.py").write_text("w = 2\n")  # cannot change a kernel
    assert _numba_cache.cache_dir() == first
    seen = {first}
    for name in ("helper.py", "_other.py", "_kernel.py"):  # imported by a kernel, or one
        (tmp_path / name).write_text((tmp_path / name).read_text() + "# changed\n")
        folder = _numba_cache.cache_dir()
        assert folder not in seen and Path(folder).parent == tmp_path / "cache", name
        seen.add(folder)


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
