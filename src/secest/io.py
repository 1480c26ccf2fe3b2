"""Files in and out: model files (TOML) and atomic writes of results.

Every result file is written to a temporary file in the same folder and moved into place with
``os.replace``, so an interrupted run never leaves a half-written file behind; a command that
writes several files stages them in a hidden folder (:func:`staged_folder`) that becomes the
output folder only when all are written.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import tempfile
import tomllib
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ._validation import InputError
from .systems import LTISystem

__all__ = [
    "ModelFileError",
    "load_toml",
    "load_model",
    "read_matrix",
    "system_from_mapping",
    "write_bytes_atomic",
    "write_text_atomic",
    "write_json_atomic",
    "save_npz_atomic",
    "as_folder",
    "staged_folder",
]

MODEL_KEYS = {"A", "C", "B", "dt", "sensors", "states", "inputs", "name", "description"}


class ModelFileError(InputError):
    """A model or scenario file that cannot be read, or lacks or misspells a key."""


def load_toml(path: str | os.PathLike) -> dict:
    """Read a TOML file; errors name the file and what is wrong."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as err:
        raise ModelFileError(f"{path}: no such file") from err
    except IsADirectoryError as err:
        raise ModelFileError(f"{path}: is a directory; expected a TOML file") from err
    except tomllib.TOMLDecodeError as err:
        raise ModelFileError(f"{path}: not valid TOML ({err})") from err
    except UnicodeDecodeError as err:
        raise ModelFileError(f"{path}: not valid TOML (not UTF-8 text: {err.reason})") from err


def system_from_mapping(data: dict, source: str = "model") -> LTISystem:
    """Build an ``LTISystem`` from a mapping with keys ``A``, ``C`` and optional ``B``, ``dt``,
    ``sensors``, ``states``, ``inputs`` (matrices as lists of rows)."""
    unknown = sorted(set(data) - MODEL_KEYS)
    if unknown:
        raise ModelFileError(
            f"{source}: unknown key(s) {unknown}; expected some of {sorted(MODEL_KEYS)}"
        )
    for key in ("A", "C"):
        if key not in data:
            raise ModelFileError(f"{source}: missing key {key!r} (a matrix as an array of rows)")
    try:
        return LTISystem(
            read_matrix(data["A"], "A", source),
            read_matrix(data["C"], "C", source),
            B=None if data.get("B") is None else read_matrix(data["B"], "B", source),
            dt=data.get("dt"),
            sensor_names=data.get("sensors"),
            state_names=data.get("states"),
            input_names=data.get("inputs"),
        )
    except ModelFileError:
        raise
    except InputError as err:
        raise ModelFileError(f"{source}: {err}") from err


def read_matrix(value: object, key: str, source: str) -> np.ndarray:
    """A matrix from a parsed TOML value (an array of rows of numbers); errors name ``source``
    and ``key``. Finiteness and shape are the caller's checks (``LTISystem``, the weights)."""
    if not isinstance(value, list) or not all(isinstance(row, list) for row in value):
        raise ModelFileError(f"{source}: {key} must be an array of rows (e.g. [[1, 0], [0, 1]])")
    lengths = {len(row) for row in value}
    if len(lengths) > 1:
        raise ModelFileError(f"{source}: {key} has rows of different lengths {sorted(lengths)}")
    # TOML booleans are ints to Python, and numpy would read them as 0/1: refuse them here
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for row in value
               for v in row):
        raise ModelFileError(f"{source}: {key} must hold numbers only")
    return np.array(value, dtype=float)


def load_model(path: str | os.PathLike) -> LTISystem:
    """Load a model file (TOML with ``A``, ``C``, optional ``B``, ``dt``, ``sensors``)."""
    return system_from_mapping(load_toml(path), source=str(path))


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file + ``os.replace``)."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as err:  # name the file the user asked for, not the temporary one
        raise type(err)(err.errno, err.strerror, str(path)) from err
    try:
        # mkstemp makes the file 0600; give it the mode open() would (0666 less the umask)
        os.chmod(tmp, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: str | os.PathLike, obj: object) -> Path:
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    return write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def save_npz_atomic(path: str | os.PathLike, **arrays: np.ndarray) -> Path:
    """``np.savez_compressed`` to ``path`` atomically."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return write_bytes_atomic(path, buf.getvalue())


def as_folder(out: str | os.PathLike, name: str = "out") -> Path:
    """``out`` as a ``Path`` an output folder can be written at: a folder or a new path.

    ``name`` is the argument's name in the message (the CLI checks ``--out`` with it before a
    run, so a long run does not end on this error).

    Raises
    ------
    InputError
        If ``out`` exists and is not a folder.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(
            f"{name} {out}: exists and is not a folder; expected a folder or a new path"
        )
    return out


def _move_into(src: Path, dst: Path) -> None:
    """Move ``src``'s files into the folder ``dst`` (each with ``os.replace``: atomic), folder
    into folder (a run's subfolder merges into the one a previous run left), then remove the
    emptied ``src``."""
    for item in sorted(src.iterdir()):
        target = dst / item.name
        if item.is_dir() and target.is_dir() and not target.is_symlink():
            _move_into(item, target)
        else:
            os.replace(item, target)
    src.rmdir()


@contextlib.contextmanager
def staged_folder(out: str | os.PathLike, name: str = "out") -> Iterator[Path]:
    """Yield a temporary folder; on success its files become ``out``'s.

    ``out`` is created by renaming the temporary folder when it does not exist; when it exists
    (a folder), each file is moved into it with ``os.replace`` (each one atomic), subfolders
    merged into the ones it holds, keeping files it already holds that the run did not write.
    ``name`` is ``out``'s name in messages (the caller's argument).

    Raises
    ------
    InputError
        If ``out`` exists and is not a folder (:func:`as_folder`).
    """
    out = as_folder(out, name)
    parent = out.parent if str(out.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=parent, prefix=f".{out.name}.", suffix=".tmp"))
    except OSError as err:  # name the folder the user asked for, not the temporary one
        raise type(err)(err.errno, err.strerror, str(out)) from err
    try:
        yield tmp
        if out.exists():
            _move_into(tmp, out)
        else:
            # mkdtemp makes the folder 0700; give it the mode mkdir would
            os.chmod(tmp, 0o777 & ~_umask())
            os.rename(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
