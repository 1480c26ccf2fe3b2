import json
import os
import re

import numpy as np
import pytest

from secest.io import load_model, save_npz_atomic, write_json_atomic, write_text_atomic


def test_atomic_writes_leave_no_temporary_files(tmp_path):
    write_json_atomic(tmp_path / "a.json", {"x": 1})
    write_text_atomic(tmp_path / "sub" / "b.txt", "hello")
    save_npz_atomic(tmp_path / "c.npz", x=np.arange(3))
    assert json.loads((tmp_path / "a.json").read_text()) == {"x": 1}
    assert (tmp_path / "sub" / "b.txt").read_text() == "hello"
    assert np.load(tmp_path / "c.npz")["x"].tolist() == [0, 1, 2]
    assert sorted(p.name for p in tmp_path.rglob("*.tmp")) == []


def test_failed_write_keeps_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "r.json"
    write_json_atomic(target, {"old": True})

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        write_json_atomic(target, {"new": True})
    assert json.loads(target.read_text()) == {"old": True}
    assert list(tmp_path.glob("*.tmp")) == [] and len(list(tmp_path.iterdir())) == 1


def test_load_model_reads_names_and_dt(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text(
        'dt = 0.5\nsensors = ["a", "b"]\nA = [[0.5]]\nC = [[1.0], [2.0]]\nB = [[1.0]]\n'
    )
    sys = load_model(path)
    assert sys.dt == 0.5 and sys.sensor_names == ("a", "b") and sys.n_inputs == 1


def test_atomic_writes_get_ordinary_permissions(tmp_path):
    # mkstemp creates 0600 files; a result file must honour the umask like open() does
    old = os.umask(0o022)
    try:
        path = write_text_atomic(tmp_path / "r.txt", "x")
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o644


def test_unwritable_target_names_the_target_not_the_temporary(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(OSError, match=r"file/r\.json'") as info:
        write_json_atomic(blocker / "r.json", {})
    assert ".tmp" not in str(info.value)


def test_model_file_that_is_not_utf8_names_the_file(tmp_path):
    from secest.io import ModelFileError

    path = tmp_path / "bin.toml"
    path.write_bytes(b"\xff\xfeA = 1")
    with pytest.raises(ModelFileError, match=r"bin\.toml: not valid TOML \(not UTF-8"):
        load_model(path)


def test_model_path_that_is_a_directory_names_the_path(tmp_path):
    from secest.io import ModelFileError

    folder = tmp_path / "models.toml"
    folder.mkdir()
    with pytest.raises(ModelFileError, match=r"models\.toml: is a directory; expected a TOML file"):
        load_model(folder)


@pytest.mark.parametrize(
    ("text", "message", "why"),
    [(f"A = [[0.5, 0.0], [0.0, 0.9]]\nC = {matrix}\n", "C must hold numbers only", why)
     for matrix, why in [
         ("[[true, 0.5]]", "a TOML boolean is no number (numpy would read it as 1.0)"),
         ('[[1.0, "2"]]', "a string"), ("[[1.0, [2.0]]]", "a nested array")]]
    + [("A = [[1.0]]\nC = [[1.0]]\nsensors = 3\n",
        "sensor_names must be a sequence of strings; got 3", "names as a number")],
)
def test_model_file_contents_are_checked_with_the_path_named(tmp_path, text, message, why):
    from secest.io import ModelFileError, load_model

    path = tmp_path / "m.toml"
    path.write_text(text)
    with pytest.raises(ModelFileError, match=f"^{re.escape(str(path))}: {re.escape(message)}$"):
        load_model(path)


def test_staged_folder_names_the_callers_argument(tmp_path):
    from secest import InputError
    from secest.io import as_folder, staged_folder

    target = tmp_path / "file"
    target.write_text("x")
    with pytest.raises(InputError, match=f"^results {re.escape(str(target))}: exists and is not "
                       "a folder; expected a folder or a new path$"):
        with staged_folder(target, "results"):
            pass
    with pytest.raises(InputError, match=f"^out {re.escape(str(target))}: exists"):
        as_folder(target)
    assert as_folder(tmp_path / "new") == tmp_path / "new" and as_folder(tmp_path) == tmp_path
    assert [p.name for p in tmp_path.iterdir()] == ["file"]  # nothing made, nothing left


def test_staged_folder_writes_into_a_folder_a_previous_run_left(tmp_path):
    # a second `secest reproduce --out results` over the first: the run's subfolders merge into
    # the old ones (os.replace cannot replace a non-empty folder), other files are kept
    from secest.io import staged_folder

    out = tmp_path / "results"
    for run in ("first", "second"):
        with staged_folder(out) as tmp:
            (tmp / "config").mkdir()
            (tmp / "config" / "mitm.toml").write_text(run)
            (tmp / "config" / f"only_{run}.toml").write_text(run)
            (tmp / "results.md").write_text(run)
    assert (out / "config" / "mitm.toml").read_text() == "second"
    assert (out / "results.md").read_text() == "second"
    assert (out / "config" / "only_first.toml").read_text() == "first"  # kept
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]  # no staging folder left
