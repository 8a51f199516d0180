"""The boundary-check helpers and their message format."""

import math

import numpy as np
import pytest

from maglev_model.validation import (
    ParameterError,
    ParameterTypeError,
    check_bool,
    check_choice,
    check_diagonal_weights,
    check_finite,
    check_int,
    check_positive,
    check_positive_definite,
    check_range,
    check_shape,
    check_unknown_keys,
    require_key,
)


def test_message_format():
    with pytest.raises(ParameterError) as info:
        check_positive("plant.m", -1.0, "kg")
    assert str(info.value) == "plant.m = -1.0: expected a finite value > 0 (kg)"


def test_returns_canonical_types():
    assert check_positive("a", 2, "m") == 2.0 and isinstance(check_positive("a", 2), float)
    assert check_finite("a", np.float32(1.5)) == 1.5
    assert check_int("n", 3, low=0) == 3
    assert check_bool("b", False) is False
    assert check_choice("c", "x", ("x", "y")) == "x"


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_finite(bad):
    with pytest.raises(ParameterError, match="expected a finite value"):
        check_finite("v", bad)


@pytest.mark.parametrize("bad", ["1.0", True, None, [1.0], {}])
def test_type_errors(bad):
    with pytest.raises(ParameterTypeError):
        check_finite("v", bad)
    with pytest.raises(TypeError):
        check_positive("v", bad)


def test_range():
    assert check_range("v", 0.5, 0.0, 1.0) == 0.5
    with pytest.raises(ParameterError, match=r"^v = 1\.5: expected a finite value >= 0\.0 and <= 1\.0 \(s\)$"):
        check_range("v", 1.5, 0.0, 1.0, "s")
    with pytest.raises(ParameterError, match="> 0.0"):
        check_range("v", 0.0, 0.0, None, low_inclusive=False)


def test_int_rejects_bool_and_float():
    with pytest.raises(ParameterTypeError):
        check_int("n", True)
    with pytest.raises(ParameterTypeError):
        check_int("n", 1.0)
    with pytest.raises(ParameterError, match=">= 0"):
        check_int("n", -1, low=0)


def test_shape():
    assert check_shape("a", [[1, 2], [3, 4]], (2, 2)).dtype == float
    assert check_shape("a", [1, 2, 3], (None,)).shape == (3,)
    with pytest.raises(ParameterError, match=r"shape \(2, 2\), got shape \(3,\)"):
        check_shape("a", [1, 2, 3], (2, 2))
    with pytest.raises(ParameterTypeError):
        check_shape("a", ["x", "y"], (2,))
    with pytest.raises(ParameterTypeError):
        check_shape("a", [[1, 2], [3]], (2, 2))
    with pytest.raises(ParameterError, match="finite"):
        check_shape("a", [1.0, math.nan], (2,))


def test_require_and_unknown_keys():
    assert require_key({"a": 1}, "a", "sec") == 1
    with pytest.raises(ParameterError, match=r"^sec\.b = <missing>: expected a value \(required key\)"):
        require_key({"a": 1}, "b", "sec")
    with pytest.raises(ParameterError, match=r"^sec\.zz = 1: expected no such key; known keys: a, b$"):
        check_unknown_keys({"a": 1, "zz": 1}, ("a", "b"), "sec")


def test_weights_and_definiteness():
    assert check_diagonal_weights("w", [1.0, 0.0], 2).tolist() == [1.0, 0.0]
    with pytest.raises(ParameterError, match="> 0"):
        check_diagonal_weights("w", [1.0, 0.0], 2, strictly_positive=True)
    with pytest.raises(ParameterError, match=">= 0"):
        check_diagonal_weights("w", [1.0, -1.0], 2)
    check_positive_definite("M", np.eye(2), 2)
    with pytest.raises(ParameterError, match="symmetric"):
        check_positive_definite("M", [[1.0, 1.0], [0.0, 1.0]], 2)
    with pytest.raises(ParameterError, match="positive definite"):
        check_positive_definite("M", [[1.0, 0.0], [0.0, -1.0]], 2)
    check_positive_definite("M", [[1.0, 0.0], [0.0, 0.0]], 2, semi=True)
