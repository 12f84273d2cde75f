"""dfm2._checks: the shared argument checks and the exact messages they raise."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dfm2._checks import (
    all_close,
    check_count_fields,
    check_finite_tuple_fields,
    check_number_fields,
    check_rgb,
    check_rigid_transform,
    is_constant,
    is_negligible,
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
        (math.nan, {"low": -math.inf}, "a: must be a finite number, got nan"),
        (-math.inf, {"low": -math.inf}, "a: must be a finite number, got -inf"),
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
        (-1e300, {"low": -math.inf}),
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


@given(
    st.lists(st.floats(-10, 10), min_size=1, max_size=9),
    st.floats(-1e-3, 1e-3),
    st.sampled_from([0.0, 1e-9, 1e-6, 1e-4]),
)
def test_all_close_answers_as_np_allclose(b: list[float], shift: float, atol: float) -> None:
    b_arr = np.asarray(b)
    a = b_arr + shift  # shifts on both sides of atol + 1e-5·|b|
    assert all_close(a, b_arr, atol) == np.allclose(a, b_arr, atol=atol)
    a[0] = np.nan
    assert not all_close(a, b_arr, atol) and not np.allclose(a, b_arr, atol=atol)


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


@pytest.mark.parametrize(
    "value",
    [(1.0, 2), ((0.5, 1.5), (1.0, 2.0)), [3.0], ()],
)
def test_finite_tuple_fields_accept_nested_numbers(value: object) -> None:
    check_finite_tuple_fields(_Cfg(a=value), ("a",))


@pytest.mark.parametrize(
    "value",
    [(1.0, math.nan), ((0.5, 1.5), (1.0, math.inf)), (1.0, True), ("1", 2.0), 1.0, None],
)
def test_finite_tuple_fields_refuse_with_the_documented_message(value: object) -> None:
    with pytest.raises(ValueError) as info:
        check_finite_tuple_fields(_Cfg(a=value), ("a",), prefix="fan.")
    assert str(info.value) == f"fan.a: must hold finite numbers, got {value!r}"


@pytest.mark.parametrize(
    ("values", "constant"),
    [
        (np.full(50, 0.1), True),
        (np.r_[np.full(49, 0.1), 0.1 * (1 + 1e-15)], True),  # a few ulps apart
        (np.r_[np.full(49, 0.1), 0.1 * (1 + 1e-8)], False),
        (np.zeros(7), True),
        (np.array([0.0, 1e-300]), False),  # tiny, but all of its magnitude
        (np.array([-2.0, 2.0]), False),
        (np.array([]), True),
        (np.array([4.2]), True),
    ],
)
def test_is_constant_is_relative_to_the_magnitude(values: np.ndarray, constant: bool) -> None:
    assert is_constant(values) is constant


_MODERATE = st.one_of(st.just(0.0), st.floats(1e-50, 1e3), st.floats(-1e3, -1e-50))


@given(
    st.lists(_MODERATE, min_size=1, max_size=30),
    st.sampled_from([1e-200, 1e-6, 1.0, 1e6, 1e200]),
)
def test_is_constant_answers_alike_at_every_scale(values: list[float], scale: float) -> None:
    v = np.array(values)
    # scaled by a power of two (no under/overflow here) the values keep every digit,
    # so the answer must be exactly the same
    pow2 = 2.0 ** round(math.log2(scale))
    assert is_constant(v * pow2) == is_constant(v)


def test_is_negligible() -> None:
    assert is_negligible(1e-12, 1.0) and is_negligible(-1e-12, -1.0)
    assert not is_negligible(1e-8, 1.0)
    assert is_negligible(0.0, 0.0) and not is_negligible(1e-300, 0.0)
