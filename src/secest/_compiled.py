"""The compiled entry point of a numba dispatcher, for the hot call sites (internal).

A numba dispatcher types each argument of every call and picks the overload compiled for those
types (by ``timeit``, a trivial kernel of eight arrays: 0.72 µs a call through the dispatcher,
0.50 through the entry point; a compiled streaming step has eight, the filter step ten
arguments). Its compiled entry point skips that
and checks an array argument no further than its item size: a wrong dimension or layout is
read as the compiled one (out of bounds). So only a call site whose every call passes the
types it was looked up for calls it: a step's own buffers, and rows, inputs and flags checked
beforehand (see each caller).
"""

from __future__ import annotations

from collections.abc import Callable


def entry_point(dispatcher, argtypes: tuple | None = None, args: tuple = ()) -> Callable:
    """``dispatcher``'s compiled entry point for ``argtypes`` (numba types), or for the types
    of ``args`` (a call's arguments, which the dispatcher has compiled or loads from its cache),
    or ``dispatcher`` itself where this numba offers no such entry point."""
    try:
        if argtypes is None:
            from numba import typeof

            argtypes = tuple(typeof(a) for a in args)
        # (an overload compiled already, first: numba refuses ``compile`` on a dispatcher
        # compiled for explicit signatures, "compilation disabled", before it looks one up)
        existing = dispatcher.overloads.get(tuple(argtypes))
        if existing is not None:
            return existing.entry_point
        return dispatcher.compile(argtypes)
    except Exception:  # (a numba whose dispatcher differs: the dispatcher, which types anew)
        return dispatcher


class EntryPointCall:
    """The compiled call of a streaming step (``fast``'s ``CompiledStep``, l0's ``L0Step``):
    ``self._run`` starts as :meth:`_first_call`, which calls the kernel ``self._kernel``
    through its dispatcher (which compiles it or loads it from the cache) and then puts the
    kernel's :func:`entry_point` for that call's types in ``self._run``. A subclass declares
    the two slots and guarantees that every later call passes the same types."""

    __slots__ = ()

    def _first_call(self, *args):
        answer = self._kernel(*args)
        self._run = entry_point(self._kernel, args=args)
        return answer
