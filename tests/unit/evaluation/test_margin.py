"""SuperQ-GRASP's validation margin in the evaluation (EvalConfig.superq_margin_m)."""

from __future__ import annotations

import pytest

from sqgrasp.core.errors import InvalidInput
from sqgrasp.evaluation.harness import EvalConfig, superq_margin_m


def test_the_margin_applies_to_models_that_are_not_the_ground_truth() -> None:
    assert superq_margin_m(EvalConfig(objects=("box_1",))) == 0.0  # the default: none
    for variant in ("reconstructed", "built"):
        cfg = EvalConfig(objects=("box_1",), variant=variant, superq_margin_m=0.003)
        assert superq_margin_m(cfg) == 0.003
    cfg = EvalConfig(objects=("box_1",), variant="original", superq_margin_m=0.003)
    assert superq_margin_m(cfg) == 0.0


@pytest.mark.parametrize("margin", [-0.001, 0.06, float("nan")])
def test_a_bad_margin_is_refused(margin: float) -> None:
    with pytest.raises(InvalidInput, match="margin_m"):
        EvalConfig(objects=("box_1",), superq_margin_m=margin)
