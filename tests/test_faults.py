"""Fault injection: whatever stage fails or is interrupted, the previous outputs keep their bytes,
no temporary file and no worker process remains, and the exit code says what happened (2 failed,
130 interrupted), in one line without a traceback.

Each run goes through the console script's own process (``console.main``) in a driver that
patches one stage to fail: raise an exception, report a full disk (ENOSPC from the writer), or
send the process SIGINT or SIGTERM while that stage runs."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import wait_until

from orthoglide_cam.output.atomic import TEMP_RE

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow

# 300 cutting moves in the XY plane: about 300 sweeps, two union chunks, so the simulation uses
# its worker processes; verdict OK (warnings only) so every output is written
ZIGZAG = ("G21 G90 G17 M3 S10000\nG0 Z5\nG0 X-5 Y-20\nG1 Z-1 F300\n"
          + "".join(f"G1 X{5 if i % 2 == 0 else -5} Y{-20 + 0.12 * i:.3f} F3000\n" for i in range(300))
          + "G0 Z5\nM2\n")

# stage -> (function to patch, when its fault strikes: before or after the real call)
STAGES = {
    "plan": ("orthoglide_cam.timing.plan", "plan", "before"),
    "simulate": ("orthoglide_cam.sim.workers", "from_arrays", "before"),  # worker processes running
    "export": ("orthoglide_cam.output.setpoints", "format_rows", "after"),   # midway: header written
    "stl": ("orthoglide_cam.sim.removal", "write_stl", "after"),          # whole STL, not committed
    "report": ("orthoglide_cam.report.job_report", "render_html", "before"),
    "json": ("orthoglide_cam.report.job_report", "write_json", "after"),
}

DRIVER = '''
import errno, importlib, os, signal, sys, time
stage_mod, fn_name, when, mode, marker = sys.argv[1:6]
sys.argv = ["orthoglide-post", *sys.argv[6:]]
mod = importlib.import_module(stage_mod)
real = getattr(mod, fn_name)

def fault():
    open(marker, "w").close()
    if mode == "exception":
        raise RuntimeError("injected fault")
    if mode == "enospc":
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    if mode == "external":          # the test sends the signal to the command
        time.sleep(120)
        return
    os.kill(os.getpid(), {"sigint": signal.SIGINT, "sigterm": signal.SIGTERM}[mode])
    time.sleep(60)                  # the handler raises before this ends

def patched(*a, **k):
    if when == "before":
        fault()
    r = real(*a, **k)
    if when == "after":
        fault()
    return r
setattr(mod, fn_name, patched)
from orthoglide_cam.console import main
main()
'''

PREVIOUS = {"zig.nc.setpoints.csv": b"t,rho1,rho2,rho3,line\nprevious good stream\n",
            "r.json": b'{"previous": true}\n', "r.html": b"<p>previous report</p>\n",
            "p.stl": b"solid previous\nendsolid previous\n"}


def _processes_with(needle: str) -> list[int]:
    """Live processes whose command line holds ``needle`` (our workers carry the command's pid or
    the driver's path)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) != os.getpid():
            try:
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
                state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
            except OSError:
                continue
            if needle in cmd and state != "Z":
                out.append(int(d.name))
    return out


def _setup(tmp_path, programs=("zig.nc",)):
    out = tmp_path / "out"
    out.mkdir()
    for name, data in PREVIOUS.items():
        (out / name).write_bytes(data)
    for p in programs:
        (tmp_path / p).write_text(ZIGZAG)
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER)
    return out, driver


def _check_after(out, driver, extra=()):
    for name, data in PREVIOUS.items():
        assert (out / name).read_bytes() == data, name
    assert sorted(p.name for p in out.iterdir()) == sorted([*PREVIOUS, *extra])
    deadline = time.time() + 10
    while _processes_with(str(driver)) and time.time() < deadline:
        time.sleep(0.1)
    assert _processes_with(str(driver)) == [], "a worker process outlived the command"


ARGS = ["-o", "out", "--json", "out/r.json", "--report", "out/r.html", "--stl", "out/p.stl", "-q"]


# every stage, every kind of fault at least once (about 10 s a run); the rest with -m nightly
CASES = [("plan", "exception"), ("plan", "sigint"), ("simulate", "sigterm"), ("simulate", "sigint"),
         ("simulate", "exception"), ("export", "enospc"), ("export", "sigint"), ("export", "sigterm"),
         ("stl", "enospc"), ("stl", "sigterm"), ("report", "exception"), ("report", "sigint"),
         ("json", "enospc"), ("json", "sigterm")]
WRITERS = ("export", "stl", "json")       # the stages that write (a full disk can strike there)
NIGHTLY = [(s, m) for s in STAGES for m in ("exception", "enospc", "sigint", "sigterm")
           if (s, m) not in CASES and (m != "enospc" or s in WRITERS)]


@pytest.mark.parametrize("stage,mode", CASES + [pytest.param(*c, marks=pytest.mark.nightly) for c in NIGHTLY])
def test_a_failing_stage_leaves_the_previous_outputs(tmp_path, stage, mode):
    out, driver = _setup(tmp_path)
    marker = tmp_path / "fault-struck"
    mod, fn, when = STAGES[stage]
    r = subprocess.run([sys.executable, str(driver), mod, fn, when, mode, str(marker), "zig.nc", *ARGS],
                       cwd=tmp_path, capture_output=True, text=True, timeout=600,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert marker.exists(), f"the {stage} stage was never reached: {r.stderr}"
    assert r.returncode == (130 if mode.startswith("sig") else 2), r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    if mode == "enospc":
        assert "error: cannot write" in r.stderr and "No space left on device" in r.stderr
    elif mode == "exception":
        assert "zig.nc: error: internal error: RuntimeError: injected fault" in r.stderr
    else:
        assert r.stderr.startswith("interrupted")
    _check_after(out, driver)


def _wait(pred, timeout):
    return wait_until(pred, timeout, 0.05)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_signal_to_the_command_stops_a_batch_and_its_workers(tmp_path, sig):
    """Two programs on the command's worker processes, each simulating on its own union workers:
    a signal to the command alone (as `timeout` or `kill` send it) ends all of them. After SIGKILL
    nobody can clean up: the workers still die with the command, and the next run in that folder
    removes the temporary files they left."""
    out, driver = _setup(tmp_path, ("zig.nc", "zag.nc"))
    marker = tmp_path / "fault-struck"
    # the signal comes once a worker has written its whole STL under a temporary name
    p = subprocess.Popen([sys.executable, str(driver), "orthoglide_cam.sim.removal", "write_stl", "after",
                          "external", str(marker), "zig.nc", "zag.nc", "-o", "out", "--stl", "out/{name}.stl",
                          "-q"], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert _wait(marker.exists, 400), "the STL stage was never reached"
        assert any(TEMP_RE.match(f.name) for f in out.iterdir())
        assert _processes_with(str(driver)), "no worker running"
        p.send_signal(sig)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    err = err.decode()
    if sig == signal.SIGKILL:
        assert _wait(lambda: not _processes_with(str(driver)), 20), "workers outlived a killed command"
        left = [f.name for f in out.iterdir() if f.name not in PREVIOUS]
        assert left and all(TEMP_RE.match(n) for n in left), left
        (tmp_path / "small.nc").write_text("G21 G90\nG0 X0 Y0 Z5\nG1 X10 F600\nM2\n")
        r = subprocess.run([sys.executable, "-m", "orthoglide_cam", "small.nc", "-o", "out", "--no-sim", "-q"],
                           cwd=tmp_path, capture_output=True, text=True, timeout=300,
                           env={**os.environ, "PYTHONPATH": str(ROOT)})
        assert r.returncode == 0, r.stderr
        _check_after(out, driver, extra=["small.nc.setpoints.csv"])
        return
    assert p.returncode == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    _check_after(out, driver)


def _catches_sigterm(pid: int) -> bool:
    """The command's handlers are in place (the interpreter itself never catches SIGTERM)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) >> (signal.SIGTERM - 1) & 1)
    except OSError:
        pass
    return False


@pytest.mark.parametrize("delay_s", [0.0, 0.1, 0.4, 1.5])
def test_ctrl_c_at_start_up_exits_130_quietly(tmp_path, delay_s):
    """From the command's first line on (the imports of click, numpy, toppra, the machine, the
    interpreter, the worker start-up all come after), Ctrl-C ends it with 130 and at most one line.
    Before it, for the interpreter's own start-up (some 30 ms), Python's default handler acts."""
    (tmp_path / "zig.nc").write_text(ZIGZAG)
    p = subprocess.Popen([sys.executable, "-m", "orthoglide_cam", "zig.nc", "-o", "out"], cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert _wait(lambda: _catches_sigterm(p.pid) or p.poll() is not None, 60)
    time.sleep(delay_s)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) <= 1, err
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").iterdir())
