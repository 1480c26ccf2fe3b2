"""The shape of the source tree that docs/architecture.md promises: files by concern (no module
over ~500 lines), one builder of every DecodeResult, no ``eval`` of configuration text, and the
streaming front end on the Method interface alone. Read from the source, not run."""

from __future__ import annotations

import ast
from pathlib import Path

import secest

SRC = Path(secest.__file__).parent
#: "no module over ~500 lines" (docs/architecture.md's module map); a little slack for a docstring
MAX_LINES = 510
#: modules still over it, each with what would split it (empty when every module fits)
OVER: dict[str, str] = {}


def _modules():
    return sorted(p for p in SRC.rglob("*.py") if "__pycache__" not in p.parts)


def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"))


def test_no_module_is_over_about_500_lines():
    long = {str(p.relative_to(SRC)): n for p in _modules()
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES}
    assert set(long) <= set(OVER), {k: v for k, v in long.items() if k not in OVER}
    # an entry that fits now is taken off the list
    assert set(OVER) <= set(long), set(OVER) - set(long)


def test_every_decode_result_is_built_in_one_place():
    """``DecodeResult(...)`` is called in ``SecureDecoder.result`` only (the batch has its own
    record, built once in ``decode_many``): every front end, streaming included, goes there."""
    def builds(node):  # DecodeResult(...) or module.DecodeResult(...)
        return isinstance(node, ast.Call) and (
            (isinstance(node.func, ast.Name) and node.func.id == "DecodeResult")
            or (isinstance(node.func, ast.Attribute) and node.func.attr == "DecodeResult"))

    calls = [str(path.relative_to(SRC)) for path in _modules()
             for node in ast.walk(_tree(path)) if builds(node)]
    assert calls == ["decoders/secure.py"], calls
    tree = _tree(SRC / "decoders" / "secure.py")
    builders = [f.name for f in ast.walk(tree) if isinstance(f, ast.FunctionDef)
                and any(builds(n) for n in ast.walk(f))]
    assert builders == ["result"], builders
    # a compiled step's result (a PackedDecodeResult, filled when first read) is made there too
    makers = [(str(path.relative_to(SRC)), f.name) for path in _modules()
              if path.name != "result.py" for f in ast.walk(_tree(path))
              if isinstance(f, ast.FunctionDef) and any(
                  isinstance(n, ast.Name) and n.id == "PackedDecodeResult" for n in ast.walk(f))]
    assert makers == [("decoders/secure.py", "result")], makers


def test_no_configuration_text_is_evaluated():
    """Scenario files and sweep configs are checked by ``secest.schema`` against the dataclass
    annotations, not by evaluating annotation strings."""
    used = [(str(p.relative_to(SRC)), n.lineno) for p in _modules() for n in ast.walk(_tree(p))
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)
            and n.func.id in ("eval", "exec")]
    assert used == []


def test_streaming_reads_no_private_attribute_of_the_decoder_or_its_methods():
    """``StreamingDecoder`` uses ``SecureDecoder``'s public interface (``full``, ``method_for``,
    ``solve``, ``result``, ``window_end``) and the Method's declared capabilities: it reads no
    ``_name`` of any object but itself."""
    tree = _tree(SRC / "decoders" / "streaming.py")
    private = sorted({
        f"{ast.unparse(n.value)}.{n.attr}" for n in ast.walk(tree)
        if isinstance(n, ast.Attribute) and n.attr.startswith("_") and not n.attr.startswith("__")
        and not (isinstance(n.value, ast.Name) and n.value.id == "self")
    })
    assert private == [], private


def test_streaming_imports_only_the_decoders_interface():
    """Its imports within ``secest.decoders``: the interface (``base``, ``result``) and the front
    end (``secure``), not a method's own modules."""
    tree = _tree(SRC / "decoders" / "streaming.py")
    local = set()
    for n in ast.walk(tree):  # relative (from .base) and absolute (secest.decoders.base) imports
        if isinstance(n, ast.ImportFrom) and n.level == 1:
            local.add(n.module)
        elif isinstance(n, ast.ImportFrom) and n.level == 0 and (n.module or "").startswith(
                "secest.decoders."):
            local.add(n.module.removeprefix("secest.decoders."))
        elif isinstance(n, ast.Import):
            local.update(a.name.removeprefix("secest.decoders.") for a in n.names
                         if a.name.startswith("secest.decoders."))
    assert sorted(local) == ["base", "result", "secure"], sorted(local)


def test_each_method_declares_what_it_overrides():
    """The Method interface's capabilities are what a method really does: ``batch`` exactly when
    it vectorises ``solve_batch``; only a ``warm_start`` method has a guess to use and a
    compiled ``stepper`` (which carries the warm state)."""
    from secest.decoders import METHODS
    from secest.decoders.base import Method

    for name, cls in METHODS.items():
        assert cls.batch == (cls.solve_batch is not Method.solve_batch), name
        if cls.stepper is not Method.stepper:
            assert cls.warm_start, name
