"""Input checks shared by every public boundary.

Each check names the argument, says what was expected and what came, and returns a clean
float64 array (or int) so that the code behind the boundary never re-checks.
"""

from __future__ import annotations

import numbers

import numpy as np


class InputError(ValueError):
    """Bad input to a secest function: the message names the argument and what was wrong."""


class SecestWarning(UserWarning):
    """Warnings issued by secest."""


_AXIS_WORDS = {1: ("entries",), 2: ("rows", "columns"), 3: ("windows", "rows", "columns")}


def _shape_text(shape: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"


#: What ``np.asarray`` makes of non-numeric input, for the message (dtype kind → words).
_NOT_NUMERIC = {
    "b": "a boolean array",
    "O": "an array of Python objects",
    "U": "an array of strings",
    "S": "an array of bytes",
    "M": "an array of datetimes",
    "m": "an array of timedeltas",
    "V": "a structured array",
}


def _real_float64(name: str, value: object, expected: str) -> np.ndarray:
    """``value`` as a float64 array: integers and floats convert; complex, boolean, object,
    string and ragged input is an InputError naming ``name`` (never a silent cast)."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as err:  # ragged nested lists, objects numpy refuses
        raise InputError(
            f"{name} must be {expected}; got {type(value).__name__} that is not a rectangular "
            "array of numbers"
        ) from err
    kind = arr.dtype.kind
    if kind == "c":
        raise InputError(
            f"{name} must be real; got a complex array (dtype {arr.dtype}): pass its .real "
            "if the imaginary part is rounding noise"
        )
    if kind in _NOT_NUMERIC:
        if arr.ndim:
            raise InputError(f"{name} must be {expected}; got {_NOT_NUMERIC[kind]} "
                             f"(dtype {arr.dtype})")
        text = repr(value)
        text = text if len(text) <= 40 else text[:37] + "..."
        raise InputError(f"{name} must be {expected}; got {type(value).__name__} {text}")
    return arr.astype(np.float64, copy=False)  # kinds i, u, f: exact or rounded, never a warning


def as_array(
    name: str,
    value: object,
    ndim: int,
    shape: tuple[int | None, ...] | None = None,
    *,
    allow_nan: bool = False,
    labels: tuple[str, ...] | None = None,
) -> np.ndarray:
    """Return ``value`` as a float64 array of ``ndim`` dimensions, checked.

    Integer arrays convert to float; complex, boolean, object and string arrays are an error.

    ``shape`` entries that are not None must match; ``labels`` give the name of each
    dimension's expected size for the message (e.g. ``"n_sensors=5"``). NaN is allowed only
    with ``allow_nan`` (it then means a missing value); infinities never are.
    """
    arr = _real_float64(name, value, "a numeric array")
    if arr.ndim != ndim:
        raise InputError(f"{name} must be a {ndim}-D array; got shape {arr.shape}")
    if shape is not None:
        for axis, (want, got) in enumerate(zip(shape, arr.shape, strict=True)):
            if want is not None and want != got:
                what = _AXIS_WORDS[ndim][axis] if ndim in _AXIS_WORDS else f"entries on axis {axis}"
                label = labels[axis] if labels and labels[axis] else str(want)
                raise InputError(
                    f"{name} has {got} {what}; expected {label} (shape {_shape_text(shape)}, "
                    f"got {arr.shape})"
                )
    if allow_nan:
        if np.isinf(arr).any():
            raise InputError(f"{name} contains infinite entries; expected finite values or NaN")
    elif not np.isfinite(arr).all():
        bad = int((~np.isfinite(arr)).sum())
        raise InputError(f"{name} contains {bad} non-finite entries; expected finite values")
    return np.ascontiguousarray(arr)


_F64 = np.dtype(np.float64)  # a float64 array's dtype is this object (as_row's fast test)


def as_row(name: str, value: object, size: int) -> np.ndarray:
    """``value`` as one measurement row: :func:`as_array` of one dimension with ``size``
    entries (``n_sensors`` in the message), NaN allowed (a missing entry), no infinity.

    The one row check of the streaming entries (a filter's step, a decoder's update), with a
    fast path for what they are mostly given, a float64 row of the right length, which is
    returned as it is: its entries' sum in Python floats is finite (no NaN, no infinity: ~0.3
    µs against ~1 µs for a numpy scan of five entries), or, when it is not (a NaN, or an
    overflow of the sum), no entry is infinite.
    """
    if type(value) is np.ndarray and value.dtype is _F64 and value.shape == (size,):
        total = sum(value.tolist())
        if total - total == 0.0 or not np.count_nonzero(np.isinf(value)):
            return value
    return as_array(name, value, 1, (size,), allow_nan=True, labels=(f"n_sensors={size}",))


#: Relative tolerance of the symmetry check of covariances and weights (against ``max |entry|``).
SYMMETRY_RTOL = 1e-9
#: A covariance counts as positive semi-definite when its smallest eigenvalue is at least
#: ``-PSD_RTOL · max eigenvalue``.
PSD_RTOL = 1e-10


def as_float_array(name: str, value: object) -> np.ndarray:
    """Return ``value`` (a number or an array of any shape) as a float64 array, unchecked
    otherwise; None and non-numeric values are an error."""
    if value is None:
        raise InputError(f"{name} must be a number or a numeric array; got None")
    return _real_float64(name, value, "a number or a numeric array")


def as_covariance(
    name: str,
    value: object,
    size: int,
    *,
    definite: bool,
    label: str | None = None,
    matrix_only: bool = False,
) -> np.ndarray:
    """Return ``value`` as a symmetric ``(size, size)`` covariance or weight matrix, checked.

    A scalar means ``value · I``, a 1-D array the diagonal (unless ``matrix_only``, which asks
    for a 2-D array). ``definite`` asks for a positive definite matrix (measurement noise, the
    input weight ``R``), otherwise positive semi-definite (process noise, the state weight
    ``Q``). ``label`` names the expected size in messages (default ``"size=<size>"``). The
    result is symmetrised: ``(M + Mᵀ) / 2``.

    Raises
    ------
    InputError
        If the shape is wrong, an entry is not finite, or the matrix is not symmetric (within
        ``SYMMETRY_RTOL · max |entry|``) or not positive (semi-)definite (within
        ``PSD_RTOL · max eigenvalue``).
    """
    label = label or f"size={size}"
    if matrix_only:
        M = as_array(name, value, 2, (size, size), labels=(label, label))
    else:
        arr = as_float_array(name, value)
        if arr.ndim == 0:
            M = float(as_array(name, arr.reshape(1), 1)[0]) * np.eye(size)
        elif arr.ndim == 1:
            M = np.diag(as_array(name, arr, 1, (size,), labels=(label,)))
        else:
            M = as_array(name, arr, 2, (size, size), labels=(label, label))
    scale = max(float(np.abs(M).max(initial=0.0)), np.finfo(float).tiny)
    asym = float(np.abs(M - M.T).max(initial=0.0))
    if asym > SYMMETRY_RTOL * scale:
        raise InputError(f"{name} must be symmetric; got max |{name} - {name}.T| = {asym:.3g}")
    M = 0.5 * (M + M.T)
    eig = np.linalg.eigvalsh(M)
    if definite:
        try:
            np.linalg.cholesky(M)
        except np.linalg.LinAlgError:
            ok = False
        else:
            ok = eig.min() > 0
        if not ok:
            raise InputError(
                f"{name} must be positive definite; got smallest eigenvalue {eig.min():.3g}"
            )
    elif eig.min() < -PSD_RTOL * max(eig.max(), np.finfo(float).tiny):
        raise InputError(
            f"{name} must be positive semi-definite; got smallest eigenvalue {eig.min():.3g}"
        )
    return np.ascontiguousarray(M)


def as_int(name: str, value: object, *, low: int | None = None, high: int | None = None) -> int:
    """Return ``value`` as an int in ``[low, high]``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InputError(f"{name} must be an integer; got {value!r}")
    value = int(value)
    if low is not None and value < low or high is not None and value > high:
        lo = "-inf" if low is None else low
        hi = "inf" if high is None else high
        raise InputError(f"{name} must be in [{lo}, {hi}]; got {value}")
    return value


def _real_number(name: str, value: object, expected: str) -> float:
    """``value`` as a float (maybe non-finite); booleans, complex numbers and non-numbers are
    an error "``name`` must be ``expected``" (never a silent cast)."""
    if isinstance(value, bool | np.bool_ | complex | np.complexfloating):
        raise InputError(f"{name} must be {expected}; got {value!r}")
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as err:
        raise InputError(f"{name} must be {expected}; got {value!r}") from err


def as_positive_float(name: str, value: object) -> float:
    """Return ``value`` as a finite float > 0 (booleans and complex numbers are an error)."""
    out = _real_number(name, value, "a positive number")
    if not np.isfinite(out) or out <= 0:
        raise InputError(f"{name} must be a positive finite number; got {value!r}")
    return out


def as_float(name: str, value: object, *, low: float | None = None) -> float:
    """Return ``value`` as a finite float, ``>= low`` when given (booleans and complex numbers
    are an error, never a silent cast)."""
    expected = "a finite number" + ("" if low is None else f" >= {low:g}")
    out = _real_number(name, value, expected)
    if not np.isfinite(out) or (low is not None and out < low):
        raise InputError(f"{name} must be {expected}; got {value!r}")
    return out


def as_names(name: str, value: object, count: int, default_prefix: str) -> tuple[str, ...]:
    """Return ``count`` distinct string names, or defaults ``prefix0, prefix1, ...``."""
    if value is None:
        return tuple(f"{default_prefix}{i}" for i in range(count))
    items = None if isinstance(value, str) else _items(value)
    if items is None or not all(isinstance(v, str) for v in items):
        raise InputError(f"{name} must be a sequence of strings; got {value!r}")
    names = tuple(str(v) for v in items)  # plain str: numpy's str_ prints as np.str_('…')
    if len(names) != count:
        raise InputError(f"{name} has {len(names)} names; expected {count}")
    if len(set(names)) != count:
        raise InputError(f"{name} has repeated names: {names}")
    return names


def _items(value: object) -> list | None:
    """``value``'s items as a list (iterated once), or None when it is not iterable."""
    try:
        return list(value)  # type: ignore[call-overload]
    except TypeError:
        return None


def readonly(arr: np.ndarray) -> np.ndarray:
    """Mark ``arr`` read-only and return it (used in frozen dataclasses' ``__post_init__``)."""
    arr.setflags(write=False)
    return arr


def freeze_arrays(obj: object, *names: str) -> None:
    """Make the named array attributes of a frozen dataclass read-only (in place: callers pass
    arrays the object owns)."""
    for attr in names:
        value = getattr(obj, attr)
        if isinstance(value, np.ndarray) and value.flags.writeable:
            value.setflags(write=False)


def as_rng(rng: object) -> np.random.Generator:
    """Normalise ``rng`` (a Generator, an int seed, a SeedSequence or None) once."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (numbers.Integral, np.random.SeedSequence)):
        return np.random.default_rng(rng)  # type: ignore[arg-type]
    raise InputError(
        f"rng must be a numpy Generator, an int seed or None; got {type(rng).__name__}"
    )
