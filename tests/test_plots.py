"""Plots: matplotlib is an optional extra, and its absence is a clear ImportError."""

import sys

import pytest

from secest import plots


def test_missing_matplotlib_names_the_extra(monkeypatch, tmp_path):
    # a None entry in sys.modules makes `import matplotlib` raise ImportError
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(ImportError, match=r"plots need matplotlib: pip install 'secest\[plots\]'"):
        plots.pyplot()
    with pytest.raises(ImportError, match=r"plots need matplotlib"):
        plots.plot_supports(tmp_path / "s.png", {"secure": [3, 4]}, 5)
    assert not (tmp_path / "s.png").exists()
