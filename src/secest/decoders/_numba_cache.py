"""numba's on-disk cache for the compiled fast path, invalidated by any of its files.

numba keys a cached function on its own source file only: a kernel in ``_fast_numba.py`` that
calls a helper in ``_numba_simplex.py`` would keep running the helper's old code after an edit
(or a mutation-testing mutant) of that file. Imported before any ``@njit(cache=True)`` of the
fast path runs, this registers a cache locator for the files in :data:`FILES` whose source stamp
is the hash of all of them together. It uses numba's cache locator classes (internal API): if
they are not where this numba keeps them, nothing is registered and numba's own per-file
stamps apply.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

#: The modules of the compiled fast path, and the numpy module whose constants (tolerances,
#: iteration limits) the kernels take as compile-time constants, and l0's kernels (its step
#: calls the verification's helpers): an edit to any recompiles all.
FILES = ("_lad_numpy.py", "_numba_layout.py", "_numba_linalg.py", "_numba_share.py",
         "_numba_simplex.py", "_numba_witness.py", "_fast_numba.py", "_numba_stream.py",
         "_numba_l0.py", "_numba_l0_step.py")
_HERE = Path(__file__).resolve().parent


def _stamp() -> str:
    stats = tuple((st.st_mtime_ns, st.st_size) for st in ((_HERE / f).stat() for f in FILES))
    return _hash(stats)


@functools.lru_cache(maxsize=8)
def _hash(stats: tuple) -> str:
    """The files' joint content hash (``stats`` keys the memo: an edit changes them)."""
    h = hashlib.sha256()
    for name in FILES:
        h.update((_HERE / name).read_bytes())
    return h.hexdigest()


def _ours(py_file: str) -> bool:
    try:
        path = Path(py_file).resolve()
    except OSError:
        return False
    return path.parent == _HERE and path.name in FILES


def _register() -> bool:
    try:
        from numba.core import caching
    except ImportError:
        return False
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    names = ("UserProvidedCacheLocator", "InTreeCacheLocator", "UserWideCacheLocator")
    bases = [getattr(caching, name, None) for name in names]
    if (impl is None or not isinstance(getattr(impl, "_locator_classes", None), list)
            or None in bases):
        return False
    added = []
    for base in bases:
        class _Joint(base):  # type: ignore[misc, valid-type]
            """``base`` with the fast path's joint stamp."""

            secest_here = _HERE  # (a second copy of the package registers its own)

            def get_source_stamp(self):
                return _stamp()

            @classmethod
            def from_function(cls, py_func, py_file):
                return super().from_function(py_func, py_file) if _ours(py_file) else None

        _Joint.__name__ = _Joint.__qualname__ = f"SecestJoint{base.__name__}"
        added.append(_Joint)
    # once per copy of these files: a copy imported beside this one (an A/B of two checkouts
    # in one process) must stamp its own kernels, not fall back to numba's per-file stamps
    if not any(getattr(c, "secest_here", None) == _HERE for c in impl._locator_classes):
        impl._locator_classes[:0] = added
    return True


REGISTERED = _register()
