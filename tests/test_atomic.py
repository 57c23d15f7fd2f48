"""Outputs appear whole or not at all, and keep a previous good file on failure."""
import os
import stat

import pytest

from orthoglide_cam.atomic import atomic_path, atomic_write


def test_success_replaces_and_has_normal_mode(tmp_path):
    p = tmp_path / "out.csv"
    p.write_text("old\n")
    with atomic_write(p) as f:
        f.write("new\n")
    assert p.read_text() == "new\n"
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask
    assert [x.name for x in tmp_path.iterdir()] == ["out.csv"]


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_failure_keeps_previous_output(tmp_path, exc):
    p = tmp_path / "out.csv"
    p.write_text("good\n")
    with pytest.raises(exc):
        with atomic_write(p) as f:
            f.write("half")
            raise exc()
    assert p.read_text() == "good\n"
    assert [x.name for x in tmp_path.iterdir()] == ["out.csv"]


def test_atomic_path_for_writers_that_want_a_name(tmp_path):
    p = tmp_path / "part.stl"
    with pytest.raises(ValueError):
        with atomic_path(p) as tmp:
            tmp.write_bytes(b"partial")
            raise ValueError
    assert not p.exists() and not list(tmp_path.iterdir())
    with atomic_path(p) as tmp:
        assert tmp.suffix == ".stl"
        tmp.write_bytes(b"solid")
    assert p.read_bytes() == b"solid"
