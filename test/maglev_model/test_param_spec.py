"""One parameter row: the type and range its default and bounds set, named in every message."""

import numpy as np
import pytest

from maglev_model.param_spec import ParamSpec
from maglev_model.validation import ParameterError, ParameterTypeError


def test_a_value_comes_back_in_the_default_s_type():
    period = ParamSpec("period", 1e-3, "loop period", "s", 1e-5, 10.0).checked(2)
    assert period == 2.0 and type(period) is float
    assert ParamSpec("port", 47001, "port", "", 1, 65535).checked(80) == 80
    gains = ParamSpec("gain", [1.0, 1.0], "gains", "", 0.5, 2.0, size=2).checked(np.array([1, 2]))
    assert gains == [1.0, 2.0] and all(type(g) is float for g in gains)
    assert ParamSpec("topics", ["/a"], "topics").checked(("/a", "/b", "/c")) == ["/a", "/b", "/c"]


@pytest.mark.parametrize("spec,value,message", [
    (ParamSpec("period", 1e-3, "p", "s", 1e-5, 0.1), 0.2,
     "period = 0.2: expected a finite value >= 1e-05 and <= 0.1 (s)"),
    (ParamSpec("period", 1e-3, "p", "s", 1e-5, 0.1), float("inf"),
     "period = inf: expected a finite value >= 1e-05 and <= 0.1 (s)"),
    (ParamSpec("port", 47001, "p", "", 1, 65535), 0, "port = 0: expected an integer >= 1 <= 65535"),
    (ParamSpec("law", "lqg", "l", choices=("lqg", "lqi")), "pid", "law = 'pid': expected one of 'lqg', 'lqi'"),
    (ParamSpec("gain", [1.0] * 4, "g", "", 0.5, 2.0, size=4), [1.0] * 3,
     "gain = [1.0, 1.0, 1.0]: expected a list of 4 values"),
    (ParamSpec("gain", [1.0] * 4, "g", "", 0.5, 2.0), [1.0, 1.0, 3.0],
     "gain[2] = 3.0: expected a finite value >= 0.5 and <= 2.0"),
    (ParamSpec("limits", [-1.0, 1.0], "l", check=lambda v: None if v[0] < v[1] else f"limits = {v}: expected min < max"),
     [1.0, -1.0], "limits = [1.0, -1.0]: expected min < max"),
])
def test_a_bad_value_is_named_with_its_rule(spec, value, message):
    with pytest.raises(ParameterError) as err:
        spec.checked(value)
    assert str(err.value) == message
    assert spec.reason_to_reject(value) == message


@pytest.mark.parametrize("spec,value", [
    (ParamSpec("enabled", False, "e"), 1),
    (ParamSpec("port", 47001, "p", "", 1, 65535), 80.0),
    (ParamSpec("port", 47001, "p", "", 1, 65535), True),
    (ParamSpec("period", 1e-3, "p", "s"), "1e-3"),
    (ParamSpec("frame_id", "magnet", "f"), 3),
    (ParamSpec("gain", [1.0], "g"), 1.0),
])
def test_a_value_of_the_wrong_type_is_a_type_error(spec, value):
    with pytest.raises(ParameterTypeError, match=f"^{spec.name}"):
        spec.checked(value)


def test_every_default_passes_its_own_row():
    for spec in (ParamSpec("a", 1.0, "a", "", 0.0, 2.0), ParamSpec("b", [0, 1], "b", "", 0, 1, size=2),
                 ParamSpec("c", "x", "c", choices=("x",)), ParamSpec("d", True, "d")):
        assert spec.reason_to_reject(spec.default) is None
