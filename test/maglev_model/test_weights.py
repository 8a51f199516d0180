"""The diagonal weights of a design: read from flat parameter names under the design's prefix."""

import re
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import pytest

from maglev_model.validation import ParameterError
from maglev_model.weights import DiagonalWeights


@dataclass(frozen=True)
class _Weights(DiagonalWeights):
    PREFIX: ClassVar[str] = "w"
    R_SIZE: ClassVar[int] = 2
    extra: str = field(default="a", metadata={"key": "{prefix}.extra"})


def test_weights_are_read_under_the_prefix_and_give_diagonal_matrices():
    w = _Weights.from_dict({"w.q_diag": [1] * 9, "w.r_diag": [2.0, 3.0], "w.extra": "b",
                            "loop_period": 2e-3, "plant_file": None, "other": 1})
    assert w.q_diag == (1.0,) * 9 and w.extra == "b" and w.loop_period == 2e-3 and w.plant_file == ""
    np.testing.assert_array_equal(w.R, np.diag([2.0, 3.0]))
    assert w.Q.shape == (9, 9)
    assert _Weights.from_dict({"w.q_diag": [0.0] * 9, "w.r_diag": [1.0, 1.0]}).loop_period == 1e-3


@pytest.mark.parametrize("flat,words", [
    ({"w.q_diag": [1.0] * 9}, "w.r_diag = <missing>"),
    ({"w.q_diag": [1.0] * 8, "w.r_diag": [1.0, 1.0]}, "w.q_diag ="),
    ({"w.q_diag": [1.0] * 9, "w.r_diag": [1.0, 0.0]}, "w.r_diag = [1.0, 0.0]: expected 2 finite values > 0"),
    ({"w.q_diag": [1.0] * 9, "w.r_diag": [1.0, 1.0], "loop_period": 0.0}, "loop_period = 0.0"),
])
def test_bad_weights_are_named(flat, words):
    with pytest.raises(ParameterError, match="^" + re.escape(words)):
        _Weights.from_dict(flat)
