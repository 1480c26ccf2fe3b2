"""Frozen records made with one write and filled field by field as they are read (internal).

A compiled step (a decoder's streaming update, a filter's predict and update) writes its answer
into one buffer, and most of the record it returns is never read, or only in part (a monitor
reads the status, a filter a few fields). :func:`packed_class` makes, for a frozen dataclass
``base`` that keeps its fields in the instance's ``__dict__`` (no ``slots``), a subclass whose
instances hold only their source, written once by :func:`pack`; a field is made from the source
by its maker when first read and kept in the instance's ``__dict__``, where every later read
finds it first (the subclass's field is a non-data descriptor): a later read costs what a plain
record's does. Printing, comparing, hashing, pickling or copying one makes every field it has
not made and turns it into a plain ``base`` (the same layout); a pickle or copy of it, and
``dataclasses.replace``, is a plain ``base`` built by its ``__init__`` (its checks: read-only
arrays). The record holds the same values either way: the makers are its only
constructor, and a field once made is never made again (read twice, it is one object).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

__all__ = ["by_init", "pack", "packed_class"]

_SET = object.__setattr__  # (past the frozen __setattr__)
_NEW = object.__new__
_SOURCE = "_source"


def by_init(record) -> tuple:
    """``__reduce__`` of a frozen dataclass (pickle, copy): ``record`` rebuilt by its class's
    ``__init__`` from its fields, so with its checks and read-only arrays (the default reduction
    would set the unpickled, writable, arrays)."""
    return record.__class__, tuple(getattr(record, name) for name in record.__dataclass_fields__)


class _Field:
    """A field of a packed record before its first read (see the module notes)."""

    __slots__ = ("name", "make")

    def __init__(self, name: str, make: Callable[[object], object]) -> None:
        self.name, self.make = name, make

    def __get__(self, obj, cls=None):
        if obj is None:
            return self
        # (no ``obj.__dict__``: reading it makes a dict of the instance's inline values, which
        # costs more than the rest of the read; the field is set past the frozen __setattr__,
        # into the instance, where the next read finds it before this non-data descriptor)
        try:
            source = obj._source
        except AttributeError:  # filled meanwhile (another thread): the field is made
            return obj.__dict__[self.name]
        value = self.make(source)
        _SET(obj, self.name, value)
        return value


def packed_class(base: type, makers: Mapping[str, Callable[[object], object]], *, name: str,
                 doc: str, constants: Mapping[str, object] | None = None) -> type:
    """The packed subclass of the frozen dataclass ``base``: ``makers[field](source)`` makes
    each field, but those in ``constants``, the same for every record of the class (a class
    attribute until the record is made plain). ``name`` and ``doc`` are the subclass's
    (defined in ``base``'s module)."""
    fields = tuple(base.__dataclass_fields__)
    constants = dict(constants or {})
    if set(makers) | set(constants) != set(fields) or "__slots__" in base.__dict__:
        raise TypeError(f"{name}: a maker or a constant for each of {fields}, and a base "
                        "without slots")
    order = tuple((field, makers[field] if field in makers else
                   (lambda _, value=constants[field]: value)) for field in fields)

    def fill(obj) -> None:
        """Every field not yet made; ``obj`` is then a plain ``base``."""
        d = obj.__dict__
        source = d.get(_SOURCE, d)
        if source is d:  # (filled already, by another thread)
            return
        for field, make in order:
            if field not in d:
                d[field] = make(source)
        _SET(obj, "__class__", base)
        d.pop(_SOURCE, None)  # (after: a field read meanwhile still finds its source)

    def __new__(cls, *args, **kwargs):  # dataclasses.replace: a plain record
        return base(*args, **kwargs)

    def __repr__(self) -> str:
        fill(self)
        return repr(self)

    def __eq__(self, other: object) -> bool:
        fill(self)
        return self == other

    def __hash__(self) -> int:
        fill(self)
        return hash(self)

    def __reduce_ex__(self, protocol):  # pickle, copy: a plain record, built (and checked) anew
        fill(self)
        return by_init(self)

    namespace = {"__slots__": (), "__module__": base.__module__, "__qualname__": name,
                 "__doc__": doc, "__new__": __new__, "__repr__": __repr__, "__eq__": __eq__,
                 "__hash__": __hash__, "__reduce_ex__": __reduce_ex__}
    namespace.update((field, constants[field] if field in constants else _Field(field, make))
                     for field, make in order)
    return type(name, (base,), namespace)


def pack(cls: type, source: object):
    """A record of the packed class ``cls`` whose fields ``source`` makes: one write."""
    obj = _NEW(cls)
    _SET(obj, _SOURCE, source)
    return obj
