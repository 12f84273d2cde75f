"""dfm2._checks: the shared argument checks and the exact messages they raise."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from dfm2._checks import (
    check_count_fields,
    check_number_fields,
    check_rgb,
    check_rigid_transform,
)


@dataclass
class _Cfg:
    a: object = 1.0
    b: object = 2


@pytest.mark.parametrize(
    ("value", "kwargs", "message"),
    [
        (0, {"strict": True}, "a: must be a finite number > 0, got 0"),
        (-1.0, {}, "a: must be a finite number >= 0, got -1.0"),
        (1.5, {"high": 1}, "a: must be a finite number in [0, 1], got 1.5"),
        (0.0, {"low": 0.0, "strict": True}, "a: must be a finite number > 0.0, got 0.0"),
        (math.nan, {}, "a: must be a finite number >= 0, got nan"),
        (math.inf, {}, "a: must be a finite number >= 0, got inf"),
        (True, {}, "a: must be a finite number >= 0, got True"),
        ("1", {}, "a: must be a finite number >= 0, got '1'"),
        (None, {}, "a: must be a finite number >= 0, got None"),
        (
            2,
            {"low": -1, "high": 1, "what": "a cosine similarity"},
            "a: must be a cosine similarity in [-1, 1], got 2",
        ),
        (-1, {"prefix": "planner."}, "planner.a: must be a finite number >= 0, got -1"),
    ],
)
def test_number_fields_refuse_with_the_documented_message(
    value: object, kwargs: dict, message: str
) -> None:
    with pytest.raises(ValueError) as info:
        check_number_fields(_Cfg(a=value), ("a",), **kwargs)
    assert str(info.value) == message


@pytest.mark.parametrize(
    ("value", "kwargs"),
    [
        (0, {}),
        (1e-9, {"strict": True}),
        (1, {"high": 1}),
        (-1, {"low": -1, "high": 1}),
        (None, {"optional": True}),
        (np.float64(0.5), {}),  # a float subclass
    ],
)
def test_number_fields_accept_values_in_range(value: object, kwargs: dict) -> None:
    check_number_fields(_Cfg(a=value), ("a",), **kwargs)


def test_number_fields_name_the_first_bad_field() -> None:
    with pytest.raises(ValueError, match=r"^b: "):
        check_number_fields(_Cfg(a=1.0, b=-2), ("a", "b"))


@pytest.mark.parametrize("value", [0, 2.0, True, "3"])
def test_count_fields_refuse_non_integers_and_small_ones(value: object) -> None:
    with pytest.raises(ValueError) as info:
        check_count_fields(_Cfg(b=value), ("b",), prefix="slow.")
    assert str(info.value) == f"slow.b: must be an integer >= 1, got {value!r}"
    check_count_fields(_Cfg(b=0), ("b",), low=0)


def test_check_rgb_names_the_argument() -> None:
    img = np.zeros((2, 3, 3), np.uint8)
    assert check_rgb(img, "rgb") is img
    with pytest.raises(ValueError) as info:
        check_rgb(np.zeros((2, 3), np.uint8), "frame.rgb")
    assert str(info.value) == "frame.rgb: expected (H, W, 3) uint8, got (2, 3) uint8"
    with pytest.raises(ValueError, match=r"^rgb: expected \(H, W, 3\) uint8, got \(0, 3, 3\)"):
        check_rgb(np.zeros((0, 3, 3), np.uint8), "rgb")


def test_check_rigid_transform() -> None:
    c, s = math.cos(0.3), math.sin(0.3)
    T = np.array([[c, -s, 0, 1], [s, c, 0, 2], [0, 0, 1, 3], [0, 0, 0, 1]], float)
    check_rigid_transform(T, "T", 1e-9)
    for bad in (np.diag([1.0, 1.0, -1.0, 1.0]), np.diag([2.0, 1.0, 1.0, 1.0])):
        with pytest.raises(ValueError) as info:
            check_rigid_transform(bad, "pose", 1e-4)
        assert str(info.value) == (
            "pose: not a rigid transform (rotation block must be orthonormal with det +1, "
            "last row [0, 0, 0, 1])"
        )
    T[3, 0] = 1e-3
    with pytest.raises(ValueError, match=r"^pose: not a rigid transform"):
        check_rigid_transform(T, "pose", 1e-4)
    check_rigid_transform(T, "pose", 1e-2)
