"""Interrupt delivery (``orthoglide_cam.processes``): an interrupt whose exception is lost where the
handler happened to run (a library's ``except BaseException``, a finalizer) still ends the run,
and one that our code has caught is not broken off by the next.

Each case runs in a child interpreter: the handlers are process-wide."""
from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PRELUDE = """
import os, signal, sys, time
from orthoglide_cam import processes
from orthoglide_cam.processes import Interrupted, cleaning_up
processes.install_interrupt_handlers()
"""


def _run(body: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", PRELUDE + textwrap.dedent(body)], capture_output=True,
                          text=True, timeout=60, cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})


def test_an_interrupt_swallowed_by_a_library_is_raised_at_the_next_signal():
    r = _run("""
        try:
            try:                       # trimesh guards its optional imports with except BaseException
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(5)
            except BaseException:
                pass
            print("swallowed")
            os.kill(os.getpid(), signal.SIGTERM)      # the command sends it again
            time.sleep(5)
            print("not raised again")
        except Interrupted as e:
            print("raised again", e.signum)
    """)
    assert r.stdout.split() == ["swallowed", "raised", "again", "15"], r.stdout + r.stderr


def test_a_caught_interrupt_is_not_broken_off_by_the_next_signal():
    r = _run("""
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(5)
        except BaseException as e:
            assert cleaning_up(e)
            os.kill(os.getpid(), signal.SIGTERM)      # the SIGTERM a parent sends after Ctrl-C
            time.sleep(0.2)
            print("cleanup done", processes.interrupted_by())
    """)
    assert r.stdout.split() == ["cleanup", "done", "2"], r.stdout + r.stderr


def test_an_interrupt_lost_in_a_finalizer_is_delivered_again_quietly():
    r = _run("""
        class Guarded:
            def __del__(self):            # the handler runs here, where Python drops exceptions
                os.kill(os.getpid(), signal.SIGTERM)
                for _ in range(1000):
                    pass
        try:
            Guarded()
            for _ in range(10):
                time.sleep(0.1)
            print("not delivered")
        except Interrupted:
            print("delivered")
    """)
    assert r.stdout.split() == ["delivered"], r.stdout + r.stderr
    assert "Exception ignored" not in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_stop_children_resends_until_a_worker_unwinds():
    """A worker whose first SIGTERM was swallowed still ends by its own handler (exit 130), not
    by SIGKILL after the timeout."""
    r = _run("""
        import multiprocessing
        ctx = multiprocessing.get_context("fork")
        def worker(ready):
            try:
                try:
                    ready.set()
                    time.sleep(30)
                except BaseException:
                    pass                  # the first one lost
                time.sleep(30)
            except Interrupted as e:
                cleaning_up(e)
                os._exit(processes.INTERRUPTED_EXIT)
        ready = ctx.Event()
        p = ctx.Process(target=worker, args=(ready,))
        p.start()
        ready.wait(20)
        t0 = time.monotonic()
        processes.stop_children([p], timeout_s=20)
        print(p.exitcode, time.monotonic() - t0 < 10)
    """)
    assert r.stdout.split() == ["130", "True"], r.stdout + r.stderr


def test_an_interrupt_surfacing_as_an_import_error_is_an_interrupt(tmp_path, monkeypatch):
    """Ctrl-C inside an extension module's import comes out as that import's ImportError
    ("initialization failed"): the run was interrupted (exit 130 from the console, one line),
    not an internal error of ours."""
    import signal
    from click.testing import CliRunner
    from orthoglide_cam import job, processes
    from orthoglide_cam.cli import main
    from orthoglide_cam.processes import Interrupted

    def interrupted_import(*a, **k):
        processes._state["signal"] = signal.SIGINT      # as the handler records it
        raise ImportError("initialization failed")
    monkeypatch.setattr(job, "run_job", interrupted_import)
    monkeypatch.setitem(processes._state, "signal", None)
    (tmp_path / "p.nc").write_text("G0 X1\nM2\n")
    import pytest
    with pytest.raises(Interrupted):       # a BaseException: the console turns it into exit 130
        CliRunner().invoke(main, [str(tmp_path / "p.nc"), "-o", str(tmp_path)])
    assert not list(tmp_path.glob("*.setpoints.*"))
