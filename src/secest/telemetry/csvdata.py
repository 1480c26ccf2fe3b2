"""Measurement files in CSV: a header, a ``time`` column, one column per sensor and per input.

:func:`read_measurements` reads the file in chunks of rows (stdlib ``csv``, one numpy array per
chunk), so a file larger than memory streams. Every problem is a :class:`DataFileError` naming
the file, the row (1-based, the header not counted), its line, and the column.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._validation import InputError, freeze_arrays

__all__ = ["DataFileError", "MeasurementChunk", "read_measurements", "DEFAULT_CHUNK_ROWS"]

#: Rows per chunk: small enough to keep memory flat, large enough to amortise the parsing.
DEFAULT_CHUNK_ROWS = 4096
TIME_COLUMN = "time"
_MISSING = {"", "nan", "NaN", "NAN"}


class DataFileError(InputError):
    """A measurement file that cannot be read: the message names the row and the column."""


@dataclass(frozen=True, slots=True)
class MeasurementChunk:
    """Consecutive rows of a measurement file.

    Attributes
    ----------
    first_row : int
        Row number (1-based, header excluded) of the chunk's first row.
    time : ndarray, shape (N,)
    Y : ndarray, shape (N, n_sensors)
        Columns in the model's sensor order; NaN marks a missing sample.
    U : ndarray, shape (N, n_inputs)
        Known inputs in the model's input order; row ``k`` is ``u(k)``, applied after ``y(k)``.
    """

    first_row: int
    time: np.ndarray
    Y: np.ndarray
    U: np.ndarray

    def __post_init__(self) -> None:
        freeze_arrays(self, "time", "Y", "U")

    def __len__(self) -> int:
        return self.time.shape[0]


def _where(path: Path, row: int, line: int, column: str | None = None) -> str:
    col = "" if column is None else f", column {column!r}"
    return f"{path}: row {row} (line {line}){col}"


def _parse(cell: str, path: Path, row: int, line: int, column: str, *, missing_ok: bool) -> float:
    text = cell.strip()
    if text in _MISSING:
        if missing_ok:
            return math.nan
        what = "empty" if not text else repr(text)
        raise DataFileError(
            f"{_where(path, row, line, column)}: {what}; expected a number "
            "(only sensor columns may have missing samples)"
        )
    try:
        value = float(text)
    except ValueError:
        raise DataFileError(
            f"{_where(path, row, line, column)}: {text!r} is not a number"
        ) from None
    if not math.isfinite(value):
        raise DataFileError(f"{_where(path, row, line, column)}: {text!r} is not finite")
    return value


def read_measurements(
    path: str | os.PathLike,
    sensors: Sequence[str],
    inputs: Sequence[str] = (),
    *,
    chunk_rows: int = DEFAULT_CHUNK_ROWS,
) -> Iterator[MeasurementChunk]:
    """Yield the file's rows in chunks, checked.

    Parameters
    ----------
    path : path-like
        CSV with a header row. Columns: ``time`` (seconds, strictly increasing), one per name in
        ``sensors`` (empty or ``nan`` = missing sample) and one per name in ``inputs`` (known,
        never missing), in any order.
    sensors, inputs : sequence of str
        The model's sensor and input names.
    chunk_rows : int
        Rows per chunk.

    Yields
    ------
    MeasurementChunk

    Raises
    ------
    DataFileError
        For a missing file, an empty file, a header with an unknown, repeated or missing column,
        a row with the wrong number of cells, a cell that is not a finite number (or is empty
        outside a sensor column), or a time that does not increase. Errors are raised when the
        reader reaches the bad row: a caller that writes as it reads must write to a temporary
        place.
    """
    path = Path(path)
    sensors, inputs = list(sensors), list(inputs)
    try:
        fh = path.open(newline="", encoding="utf-8")
    except FileNotFoundError as err:
        raise DataFileError(f"{path}: no such file") from err
    except IsADirectoryError as err:
        raise DataFileError(f"{path}: is a directory; expected a CSV file") from err
    with fh:
        reader = csv.reader(fh)
        try:
            header = next(reader, None)
            if header is None:
                raise DataFileError(f"{path}: empty file; expected a header row")
            header = [h.strip() for h in header]
            order = _columns(path, header, sensors, inputs)
            yield from _chunks(path, reader, header, order, len(sensors), chunk_rows)
        except UnicodeDecodeError as err:
            raise DataFileError(
                f"{path}: line {reader.line_num + 1}: not UTF-8 text ({err.reason})"
            ) from err
        except csv.Error as err:
            raise DataFileError(f"{path}: line {reader.line_num}: not valid CSV ({err})") from err


def _columns(
    path: Path, header: list[str], sensors: list[str], inputs: list[str]
) -> list[tuple[int, str]]:
    """For each file column, (kind, index): kind 0 time, 1 sensor, 2 input."""
    known = {TIME_COLUMN: (0, 0)}
    known.update({name: (1, i) for i, name in enumerate(sensors)})
    known.update({name: (2, i) for i, name in enumerate(inputs)})
    seen: set[str] = set()
    order = []
    for j, name in enumerate(header, start=1):
        if name not in known:
            raise DataFileError(
                f"{path}: header (line 1), column {j}: unknown column {name!r}; expected "
                f"{TIME_COLUMN!r}, the sensors {sensors}"
                + (f" and the inputs {inputs}" if inputs else "")
            )
        if name in seen:
            raise DataFileError(f"{path}: header (line 1), column {j}: {name!r} appears twice")
        seen.add(name)
        order.append(known[name])
    absent = [n for n in [TIME_COLUMN, *sensors, *inputs] if n not in seen]
    if absent:
        raise DataFileError(f"{path}: header (line 1): missing column(s) {absent}")
    return order


def _chunks(path, reader, header, order, p, chunk_rows) -> Iterator[MeasurementChunk]:
    m = sum(1 for kind, _ in order if kind == 2)
    width = len(header)
    row = 0
    last_time = -math.inf
    while True:
        times: list[float] = []
        ys: list[list[float]] = []
        us: list[list[float]] = []
        first = row + 1
        for cells in reader:
            if not cells:  # a blank line: csv gives []
                continue
            row += 1
            line = reader.line_num
            if len(cells) != width:
                raise DataFileError(
                    f"{_where(path, row, line)}: {len(cells)} cells; expected {width} "
                    f"(the header's columns {header})"
                )
            y = [math.nan] * p
            u = [0.0] * m
            t = math.nan
            for (kind, i), name, cell in zip(order, header, cells, strict=True):
                if kind == 1:
                    y[i] = _parse(cell, path, row, line, name, missing_ok=True)
                elif kind == 2:
                    u[i] = _parse(cell, path, row, line, name, missing_ok=False)
                else:
                    t = _parse(cell, path, row, line, name, missing_ok=False)
            if not t > last_time:
                raise DataFileError(
                    f"{_where(path, row, line, TIME_COLUMN)}: {t!r} does not increase "
                    f"(previous row: {last_time!r}); expected strictly increasing times"
                )
            last_time = t
            times.append(t)
            ys.append(y)
            us.append(u)
            if len(times) >= chunk_rows:
                break
        if not times:
            if row == 0:
                raise DataFileError(f"{path}: no data rows after the header")
            return
        yield MeasurementChunk(
            first_row=first,
            time=np.array(times),
            Y=np.array(ys, dtype=float).reshape(len(times), p),
            U=np.array(us, dtype=float).reshape(len(times), m),
        )
