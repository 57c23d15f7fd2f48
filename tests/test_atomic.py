"""Outputs appear whole or not at all, and keep a previous good file on failure."""
import os
import stat

import pytest

from orthoglide_cam.output.atomic import atomic_path, atomic_write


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


@pytest.mark.parametrize("fmt", ["csv", "hal", "npz"])
def test_a_job_writes_each_output_through_one_temporary_file(tmp_path, monkeypatch, fmt):
    """The job stages each output once (``OutputSet``) and the writer fills that file in place: a
    second temporary file inside the first would hide the growing one from whoever watches the
    folder, and cost a rename per output."""
    from pathlib import Path

    from orthoglide_cam.output import setpoints
    from orthoglide_cam.output.atomic import TEMP_RE
    from orthoglide_cam.job import JobOptions, run_job

    out = tmp_path / "o"
    seen = []
    real_format, real_savez_header = setpoints.format_rows, setpoints.np.lib.format.write_array_header_2_0

    def snapshot():
        seen.append(sorted(p.name for p in out.iterdir()))

    def format_rows(*a, **k):
        snapshot()
        return real_format(*a, **k)

    def header(*a, **k):
        snapshot()
        return real_savez_header(*a, **k)
    monkeypatch.setattr(setpoints, "format_rows", format_rows)
    monkeypatch.setattr(setpoints.np.lib.format, "write_array_header_2_0", header)
    sample = Path(__file__).resolve().parents[1] / "samples" / "pocket-helical.nc"
    res = run_job(sample, JobOptions(fmt=fmt, simulate=False, out_dir=str(out), rate_hz=200))
    assert res.ok and seen
    for names in seen:
        assert len(names) == 1 and TEMP_RE.match(names[0]), names
    assert sorted(p.name for p in out.iterdir()) == [Path(res.outputs["setpoints"]).name]


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs /proc")
def test_a_zombie_writer_counts_as_gone(tmp_path):
    """A temporary file of a process that has exited but is not reaped yet (a zombie: a killed
    worker whose parent died too, in a container whose init does not reap) is stale."""
    from orthoglide_cam.output.atomic import _pid_alive, clear_stale
    pid = os.fork()
    if pid == 0:
        os._exit(0)
    try:
        for _ in range(200):            # until it is a zombie
            with open(f"/proc/{pid}/stat", "rb") as f:
                if f.read().rsplit(b")", 1)[1].split()[0] == b"Z":
                    break
            import time
            time.sleep(0.01)
        assert not _pid_alive(pid)
        assert _pid_alive(os.getpid())
        stale = tmp_path / f".out.csv.ogp{pid}-0123abcd.part"
        stale.write_text("half")
        assert clear_stale(tmp_path) == [stale] and not stale.exists()
    finally:
        os.waitpid(pid, 0)
