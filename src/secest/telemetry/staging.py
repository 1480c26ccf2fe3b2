"""An output folder that appears whole or not at all.

Commands that stream results write into a hidden temporary folder next to the target and move
it into place only when everything has been written; on any error the temporary folder is
removed, so a failed run leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .._validation import InputError

__all__ = ["staged_dir"]


@contextlib.contextmanager
def staged_dir(out: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary folder; on success its files become ``out``'s.

    ``out`` is created by renaming the temporary folder when it does not exist; when it exists
    (a folder), each file is moved into it with ``os.replace`` (each one atomic), keeping files
    it already holds that the run did not write.

    Raises
    ------
    InputError
        If ``out`` exists and is not a folder.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a folder")
    parent = out.parent if str(out.parent) else Path(".")
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=parent, prefix=f".{out.name}.", suffix=".tmp"))
    try:
        yield tmp
        if out.exists():
            for item in sorted(tmp.iterdir()):
                os.replace(item, out / item.name)
            tmp.rmdir()
        else:
            # mkdtemp makes the folder 0700; give it the mode mkdir would
            mask = os.umask(0)
            os.umask(mask)
            os.chmod(tmp, 0o777 & ~mask)
            os.rename(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
