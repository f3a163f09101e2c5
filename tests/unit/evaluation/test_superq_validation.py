"""SuperQ-GRASP's validation settings in the evaluation (EvalConfig.superq_validation)."""

from __future__ import annotations

import argparse
import dataclasses

import pytest

from sqgrasp.core.errors import InvalidInput
from sqgrasp.core.grasp_validation import (
    RECONSTRUCTION_VALIDATION,
    ValidationParams,
    level_floor,
)
from sqgrasp.evaluation import cli
from sqgrasp.evaluation.harness import EvalConfig, superq_validation


def test_models_that_are_not_the_ground_truth_are_validated_as_reconstructions() -> None:
    for variant in ("reconstructed", "built"):
        cfg = EvalConfig(objects=("box_1",), variant=variant)
        assert superq_validation(cfg) == RECONSTRUCTION_VALIDATION
        exact = EvalConfig(
            objects=("box_1",), variant=variant, superq_validation=ValidationParams()
        )
        assert superq_validation(exact) == ValidationParams()
    # On the ground truth itself SuperQ-GRASP validates as the judge does.
    cfg = EvalConfig(objects=("box_1",), variant="original")
    assert superq_validation(cfg) == ValidationParams()
    assert RECONSTRUCTION_VALIDATION.normal_radius_m > 0 and RECONSTRUCTION_VALIDATION.margin_m > 0


def test_a_bad_setting_is_refused() -> None:
    with pytest.raises(InvalidInput, match="superq_validation"):
        EvalConfig(objects=("box_1",), superq_validation=0.003)  # type: ignore[arg-type]
    with pytest.raises(InvalidInput, match="margin_m"):
        ValidationParams(margin_m=0.06)


def _parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    return parser.parse_args(["eval", "--out", "/tmp/x", *argv])


def test_the_command_line_names_the_validation_it_ran() -> None:
    assert "superq" not in cli._command_line(_parse())
    line = cli._command_line(_parse("--superq-margin-mm", "3", "--superq-exact-validation"))
    assert "--superq-margin-mm 3.0" in line and "--superq-exact-validation" in line
    assert "--superq-shift-mm 0.0" in cli._command_line(_parse("--superq-shift-mm", "0"))


def test_the_flags_set_the_validation() -> None:
    assert cli.superq_validation_of(_parse()) == RECONSTRUCTION_VALIDATION
    assert cli.superq_validation_of(_parse("--superq-exact-validation")) == ValidationParams()
    wide = cli.superq_validation_of(_parse("--superq-margin-mm", "3"))
    assert wide.margin_m == pytest.approx(0.003)
    assert wide.normal_radius_m == RECONSTRUCTION_VALIDATION.normal_radius_m
    exact_wide = cli.superq_validation_of(
        _parse("--superq-exact-validation", "--superq-margin-mm", "3")
    )
    assert exact_wide == ValidationParams(margin_m=0.003)
    with pytest.raises(InvalidInput, match="margin_m"):
        cli.superq_validation_of(_parse("--superq-margin-mm", "60"))
    unshifted = cli.superq_validation_of(_parse("--superq-shift-mm", "0"))
    assert unshifted == dataclasses.replace(RECONSTRUCTION_VALIDATION, shift_m=0.0)
    assert RECONSTRUCTION_VALIDATION.shift_m > 0.0
    both = cli.superq_validation_of(_parse("--superq-margin-mm", "3", "--superq-shift-mm", "2"))
    assert (both.margin_m, both.shift_m) == pytest.approx((0.003, 0.002))
    with pytest.raises(InvalidInput, match="shift_m"):
        cli.superq_validation_of(_parse("--superq-shift-mm", "30"))


def test_the_floor_is_given_on_a_model_that_is_not_the_ground_truth() -> None:
    for variant in ("reconstructed", "built"):
        cfg = EvalConfig(objects=("box_1",), variant=variant)
        floor = level_floor(0.0)
        assert superq_validation(cfg, floor_plane=floor).floor_plane == floor
        assert superq_validation(cfg).floor_plane is None  # no floor known, none assumed
        off = EvalConfig(objects=("box_1",), variant=variant, superq_floor=False)
        assert superq_validation(off, floor_plane=floor) == RECONSTRUCTION_VALIDATION
    # On the ground truth SuperQ-GRASP validates as the judge does, and the judge has no floor.
    original = EvalConfig(objects=("box_1",), variant="original")
    assert superq_validation(original, floor_plane=level_floor(0.0)) == ValidationParams()
    with pytest.raises(InvalidInput, match="superq_floor"):
        EvalConfig(objects=("box_1",), superq_floor="yes")  # type: ignore[arg-type]


def test_the_no_floor_flag_turns_the_floor_off_and_is_written_back() -> None:
    assert "--superq-no-floor" not in cli._command_line(_parse())
    assert "--superq-no-floor" in cli._command_line(_parse("--superq-no-floor"))
    assert _parse("--superq-no-floor").superq_no_floor and not _parse().superq_no_floor
