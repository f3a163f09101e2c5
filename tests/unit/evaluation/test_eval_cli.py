"""``sqgrasp eval`` argument handling that needs no evaluation run."""

from __future__ import annotations

from pathlib import Path

import pytest

from sqgrasp.cli import main
from sqgrasp.evaluation.dataset import dataset_names


def test_list_prints_the_dataset_names(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["eval", "--out", str(tmp_path), "--objects", "list"]) == 0
    assert capsys.readouterr().out.split() == dataset_names()


def test_an_unknown_object_is_refused_before_any_work(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    out = tmp_path / "out"
    assert main(["eval", "--out", str(out), "--objects", "box_1", "sofa_1"]) == 2
    assert "unknown synthetic object 'sofa_1'" in capsys.readouterr().err
    assert not out.exists()


def test_bad_options_are_refused(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["eval", "--out", str(tmp_path), "--objects", "box_1", "--scale", "-1"]) == 2
    assert "scale" in capsys.readouterr().err
    assert main(["eval", "--out", str(tmp_path), "--objects", "box_1", "--views", "3"]) == 2
    assert "n_views" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["eval", "--out", str(tmp_path), "--variant", "nerf"])


def test_the_cli_offers_every_harness_variant() -> None:
    # The CLI keeps its own copy so that building the parser does not import the harness.
    from sqgrasp.evaluation import cli, harness

    assert cli.VARIANTS == harness.VARIANTS == ("reconstructed", "built", "original")
