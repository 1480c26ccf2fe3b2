"""The one input-checking module: what converts, what is refused, and the exact messages."""

import re

import numpy as np
import pytest

import secest
from secest import InputError
from secest._validation import (
    as_array,
    as_covariance,
    as_float_array,
    as_positive_float,
    as_row,
)


def _exact(text: str) -> str:
    return "^" + re.escape(text) + "$"


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (np.array([1.0, 2.0 + 0.5j]),
         "Y must be real; got a complex array (dtype complex128): pass its .real if the "
         "imaginary part is rounding noise"),
        # a zero imaginary part is still complex input: no silent cast (numpy's ComplexWarning)
        (np.array([1.0, 2.0], dtype=np.complex64),
         "Y must be real; got a complex array (dtype complex64): pass its .real if the "
         "imaginary part is rounding noise"),
        ([1 + 0j, 2], "Y must be real; got a complex array (dtype complex128): pass its .real "
         "if the imaginary part is rounding noise"),
        ([True, False], "Y must be a numeric array; got a boolean array (dtype bool)"),
        (np.array([1.0, None], dtype=object),
         "Y must be a numeric array; got an array of Python objects (dtype object)"),
        (["1.0", "2.0"], "Y must be a numeric array; got an array of strings (dtype <U3)"),
        ([1, "a"], "Y must be a numeric array; got an array of strings (dtype <U21)"),
        (np.array(["2026-01-01", "2026-01-02"], dtype="datetime64[D]"),
         "Y must be a numeric array; got an array of datetimes (dtype datetime64[D])"),
        ("abc", "Y must be a numeric array; got str 'abc'"),
        ({"a": 1}, "Y must be a numeric array; got dict {'a': 1}"),
        ([[1.0, 2.0], [3.0]],
         "Y must be a numeric array; got list that is not a rectangular array of numbers"),
    ],
)
def test_non_real_or_non_numeric_input_is_refused_naming_the_argument(value, message):
    with pytest.raises(InputError, match=_exact(message)):
        as_array("Y", value, 1)


@pytest.mark.parametrize("dtype", [np.int8, np.int64, np.uint16, np.float16, np.float32])
def test_integer_and_narrow_float_input_is_accepted_as_float64(dtype):
    raw = np.array([[3, -1], [0, 7]] if np.dtype(dtype).kind != "u" else [[3, 1], [0, 7]])
    arr = as_array("Y", raw.astype(dtype), 2, (2, 2))
    assert arr.dtype == np.float64 and arr.flags.c_contiguous
    np.testing.assert_array_equal(arr, raw.astype(float))


def test_large_integers_round_to_the_nearest_float():
    big = np.array([2**53 + 1, -(2**62)], dtype=np.int64)
    np.testing.assert_array_equal(as_array("Y", big, 1), [2.0**53, -(2.0**62)])


def test_float_array_and_covariance_refuse_complex_and_booleans():
    with pytest.raises(InputError, match=_exact(
            "R must be real; got a complex array (dtype complex128): pass its .real if the "
            "imaginary part is rounding noise")):
        as_float_array("R", np.eye(2) * (1 + 1j))
    with pytest.raises(InputError, match=_exact(
            "R must be a number or a numeric array; got a boolean array (dtype bool)")):
        as_covariance("R", np.eye(2, dtype=bool), 2, definite=True)
    with pytest.raises(InputError, match=_exact("Q must be real; got a complex array")
                       .rstrip("$")):
        as_covariance("Q", 1j, 2, definite=False)
    np.testing.assert_array_equal(as_covariance("R", 4, 2, definite=True), 4.0 * np.eye(2))


@pytest.mark.parametrize("value", [True, np.bool_(True), 1 + 0j, np.complex128(2.0)])
def test_positive_float_refuses_booleans_and_complex(value):
    with pytest.raises(InputError, match=_exact(f"dt must be a positive number; got {value!r}")):
        as_positive_float("dt", value)


def test_public_boundaries_name_the_argument_for_complex_input():
    system = secest.LTISystem(np.diag([0.5, 0.9]), np.eye(2))
    with pytest.raises(InputError, match="^A must be real; got a complex array"):
        secest.LTISystem(np.diag([0.5, 0.9]) + 0j, np.eye(2))
    dec = secest.SecureDecoder(system, horizon=3)
    with pytest.raises(InputError, match="^Y must be real; got a complex array"):
        dec.decode(np.ones((3, 2)) * (1 + 1e-9j))
    kf = secest.KalmanFilter(system, Q=1e-4, R=1e-2)
    with pytest.raises(InputError, match="^y must be real; got a complex array"):
        kf.step(np.ones(2, dtype=complex))
    with pytest.raises(InputError, match=_exact("dt must be a positive number; got True")):
        secest.LTISystem(np.eye(1), np.eye(1), dt=True)


def test_integer_measurements_decode_like_the_same_floats():
    # measurements in whole centimetres: ints give exactly the float answer
    rng = np.random.default_rng(3)
    system = secest.LTISystem(np.diag([0.5, 0.8, 0.9]), rng.normal(size=(5, 3)))
    dec = secest.SecureDecoder(system, horizon=6)
    Y = np.rint(100 * (dec.phi @ rng.normal(size=3)).reshape(6, 5))
    Y[2, 1] += 5000
    a, b = dec.decode(Y.astype(np.int64)), dec.decode(Y)
    np.testing.assert_array_equal(a.x0, b.x0)
    assert a.status == b.status


@pytest.mark.parametrize(
    ("value", "low", "message"),
    [
        (True, 0, "attack_tol must be a finite number >= 0; got True"),
        (np.complex128(1.0), 0, "attack_tol must be a finite number >= 0; got np.complex128(1+0j)"),
        ("x", None, "attack_tol must be a finite number; got 'x'"),
        (float("nan"), None, "attack_tol must be a finite number; got nan"),
        (-1e-9, 0, "attack_tol must be a finite number >= 0; got -1e-09"),
        (0.5, 1.5, "attack_tol must be a finite number >= 1.5; got 0.5"),
    ],
)
def test_as_float_refuses_non_numbers_and_out_of_range(value, low, message):
    from secest._validation import as_float

    with pytest.raises(InputError, match=_exact(message)):
        as_float("attack_tol", value, low=low)


def test_as_float_accepts_ints_numpy_scalars_and_the_bound():
    from secest._validation import as_float

    assert as_float("x", np.int64(3)) == 3.0 and as_float("x", np.float32(0.5), low=0) == 0.5
    assert as_float("x", 0, low=0) == 0.0


def test_decoder_attack_tol_of_a_complex_scalar_is_an_input_error():
    system = secest.LTISystem(np.diag([0.5, 0.9]), np.eye(2))
    with pytest.raises(InputError, match=_exact(
            "attack_tol must be a finite number >= 0; got np.complex128(1+0j)")):
        secest.SecureDecoder(system, horizon=3, attack_tol=np.complex128(1.0))


@pytest.mark.parametrize(
    "row",
    [
        [1.0, -2.0, 3.0],
        [np.nan, 2.0, 3.0],  # missing: the sum is NaN, no entry infinite
        [1e308, 1e308, -5.0],  # the sum overflows; every entry finite
        [-1e308, -1e308, np.nan],
    ],
)
def test_a_row_without_infinities_passes_as_it_is(row):
    y = np.array(row)
    assert as_row("y", y, 3) is y  # the fast path returns the caller's float64 row
    strided = np.repeat(y, 2)[::2]  # any layout: the entries are what is checked
    assert as_row("y", strided, 3) is strided


@pytest.mark.parametrize(
    "row",
    [[np.inf, 1.0, 2.0], [1.0, 2.0, -np.inf], [np.nan, np.inf, 1.0], [1e308, np.inf, -np.inf]],
)
def test_a_row_with_an_infinite_entry_is_refused(row):
    with pytest.raises(InputError, match=_exact(
            "y contains infinite entries; expected finite values or NaN")):
        as_row("y", np.array(row), 3)


def test_a_row_of_another_kind_is_checked_and_converted():
    got = as_row("y", [1, 2, 3], 3)
    assert got.dtype == np.float64 and got.tolist() == [1.0, 2.0, 3.0]
    with pytest.raises(InputError, match="y has 2 entries; expected n_sensors=3"):
        as_row("y", np.zeros(2), 3)
    with pytest.raises(InputError, match="y must be a 1-D array"):
        as_row("y", np.zeros((3, 1)), 3)
