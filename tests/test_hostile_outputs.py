"""Outputs that must not lie or destroy (issue #29, items 4 and 7-10): ``--no-sim`` says in every
form that collisions with the stock were not checked; no output overwrites an input or another
output; an output on a device or FIFO is written into it, never renamed over it; no earlier run's
file stays beside a new verdict; an interrupted batch says exactly what was committed.

Devices are made in the test's own folder (``mknod``, as root): a regression replaces that node,
never the machine's ``/dev/null``."""
from __future__ import annotations

import contextlib
import io
import json
import os
import shlex
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np
import pytest

from conftest import invoke_in, wait_until
from orthoglide_cam.output.atomic import TEMP_RE

ROOT = Path(__file__).resolve().parents[1]
OK = "G21 G90\nG0 X0 Y0 Z5\nG1 X10 F600\nM2\n"
CUT = "G21 G90 M3 S10000\nG0 X0 Y0 Z5\nG1 Z-1 F300\nG1 X10 F600\nG0 Z5\nM2\n"   # simulated: a stock
RAPIDS = "G21 G90\nG0 X0 Y0 Z5\nG0 X10\nM2\n"            # no cutting move: nothing to simulate
NOT_OK = ROOT / "samples" / "stock-too-big.nc"           # STOCK_OUTSIDE_CUBE, also with --no-sim
MACHINE = '[machine]\nname = "m"\n'
NO_SIM_LINE = "# NOT SIMULATED (--no-sim, NOT_SIMULATED): collisions with the stock were not checked"


def run(cwd, *args):
    r = invoke_in(cwd, *args)
    assert "Traceback" not in r.output, r.output
    return r


def tree(folder: Path) -> dict:
    """Every entry under ``folder`` with its bytes (a link by its target, a device by its kind)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        st = p.lstat()
        key = str(p.relative_to(folder))
        if stat.S_ISLNK(st.st_mode):
            out[key] = ("link", os.readlink(p))
        elif stat.S_ISREG(st.st_mode):
            out[key] = p.read_bytes()
        elif not stat.S_ISDIR(st.st_mode):
            out[key] = (stat.S_IFMT(st.st_mode), st.st_rdev)
    return out


@pytest.fixture
def own_tmpdir(tmp_path, monkeypatch):
    """The temporary folder (where outputs into devices are staged), to see it left empty."""
    d = tmp_path / "tmpdir"
    d.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(d))
    return d


def _mknod(path: Path, minor: int):
    """A memory-driver character device (minor 3: null, 7: full) at ``path``; skip if not root."""
    try:
        os.mknod(path, 0o666 | stat.S_IFCHR, os.makedev(1, minor))
    except PermissionError:
        pytest.skip("making a device node needs root")


# ------------------------------------------------------------------------- item 4: --no-sim
def test_no_sim_says_collisions_were_not_checked_in_every_form(tmp_path):
    """The summary, the JSON, the HTML report and the setpoint header (CSV, HAL, NPZ) of a
    --no-sim run say that collisions with the stock were not checked; a simulated run's do not."""
    (tmp_path / "c.nc").write_text(CUT)
    r = run(tmp_path, "c.nc", "--no-sim", "-o", "out", "--json", "r.json", "--report", "r.html")
    assert r.exit_code == 0, r.output
    assert "  NOT SIMULATED (--no-sim): collisions with the stock were not checked" in r.output
    rep = json.loads((tmp_path / "r.json").read_text())
    [f] = [f for f in rep["findings"] if f["code"] == "NOT_SIMULATED"]
    assert f["severity"] == "info" and "collisions with the stock were not checked" in f["message"]
    assert rep["ok"] and rep["stock"]["simulated"] is False
    assert "NOT SIMULATED (--no-sim): collisions with the stock were not checked" in (tmp_path / "r.html").read_text()
    assert NO_SIM_LINE in (tmp_path / "out" / "c.nc.setpoints.csv").read_text().splitlines()[:3]
    assert run(tmp_path, "c.nc", "--no-sim", "-o", "out", "--format", "hal").exit_code == 0
    assert NO_SIM_LINE in (tmp_path / "out" / "c.nc.setpoints.hal").read_text().splitlines()[:3]
    assert run(tmp_path, "c.nc", "--no-sim", "-o", "out", "--format", "npz").exit_code == 0
    with np.load(tmp_path / "out" / "c.nc.setpoints.npz") as z:
        assert json.loads(str(z["metadata"]))["simulated"] is False
    # simulated: none of it
    r = run(tmp_path, "c.nc", "-o", "sim", "--json", "s.json", "--format", "npz")
    assert r.exit_code == 0, r.output
    assert "NOT SIMULATED" not in r.output
    assert "NOT_SIMULATED" not in {f["code"] for f in json.loads((tmp_path / "s.json").read_text())["findings"]}
    with np.load(tmp_path / "sim" / "c.nc.setpoints.npz") as z:
        assert json.loads(str(z["metadata"]))["simulated"] is True
    r = run(tmp_path, "c.nc", "-o", "sim")
    assert not (tmp_path / "sim" / "c.nc.setpoints.csv").read_text().startswith("#")


# ------------------------------------------------------------- item 7: outputs onto inputs
def _sub(t):
    (t / "lib").mkdir()
    (t / "lib" / "sub.ngc").write_text("o<sub> sub\nG1 X5 F600\no<sub> endsub\nM2\n")
    (t / "p.nc").write_text("G21 G90\nG0 X0 Y0 Z5\no<sub> call\nM2\n")
    os.symlink("lib/sub.ngc", t / "r.json")


INPUT_CASES = {   # name -> (setup, arguments, the input kept, words of the message)
    "CAMotics project beside the program": (
        lambda t: (t / "p.camotics.json").write_text(json.dumps({
            "tools": {"1": {"shape": "cylindrical", "diameter": 6, "length": 20, "units": "metric"}},
            "workpiece": {"automatic": False, "bounds": {"min": [-5, -5, -3], "max": [15, 5, 0]}}})),
        ["--json", "p.camotics.json", "--no-sim"], "p.camotics.json",
        "p.camotics.json: error: cannot write JSON report: it is the program's CAMotics project, an input"),
    "machine file": (lambda t: (t / "m.toml").write_text(MACHINE), ["--machine", "m.toml", "--json", "m.toml",
                                                                   "--no-sim"], "m.toml",
                     "m.toml: error: cannot write JSON report: it is the --machine file, an input"),
    "tool table": (lambda t: (t / "t.tbl").write_text("T1 P1 D6 ;\n"),
                   ["--tool-table", "t.tbl", "--report", "t.tbl", "--no-sim"], "t.tbl",
                   "t.tbl: error: cannot write HTML report: it is the --tool-table file, an input"),
    "stock mesh": (lambda t: (t / "s.stl").write_bytes(b"solid s\nendsolid s\n"),
                   ["--stock", "s.stl", "--stl", "s.stl"], "s.stl",
                   "s.stl: error: cannot write STL: it is the --stock file, an input"),
    "design model": (lambda t: (t / "d.stl").write_bytes(b"solid d\nendsolid d\n"),
                     ["--design", "d.stl", "--report", "d.stl"], "d.stl",
                     "d.stl: error: cannot write HTML report: it is the --design model, an input"),
    # beyond the examples: through a symlink, the setpoints, a subroutine file, a batch
    "the program through a symlink": (lambda t: os.symlink("p.nc", t / "r.json"),
                                      ["--json", "r.json", "--no-sim"], "p.nc",
                                      "r.json: error: cannot write JSON report: it is the program p.nc, an input"),
    "the machine file as the setpoints": (
        lambda t: ((t / "m.toml").write_text(MACHINE), os.symlink("m.toml", t / "p.nc.setpoints.csv")),
        ["--machine", "m.toml", "--no-sim"], "m.toml",
        "p.nc.setpoints.csv: error: cannot write setpoints: it is the --machine file m.toml, an input"),
    "a subroutine file the program calls": (_sub, ["--search-path", "lib", "--json", "r.json", "--no-sim"],
                                            "lib/sub.ngc",
                                            "r.json: error: cannot write JSON report: it is the subroutine file"),
    "where the CAMotics project goes": (lambda t: None, ["--json", "p.camotics.json", "--check"], None,
                                        "p.camotics.json: error: cannot write JSON report: it is where p.nc's "
                                        "CAMotics project goes, which every run of p.nc would read"),
}


@pytest.mark.parametrize("case", INPUT_CASES)
def test_an_output_never_overwrites_an_input(tmp_path, case):
    setup, args, kept, words = INPUT_CASES[case]
    (tmp_path / "p.nc").write_text(CUT)
    setup(tmp_path)
    before = tree(tmp_path)
    r = run(tmp_path, "p.nc", *args)
    assert r.exit_code == 2, r.output
    assert r.output.strip().startswith(words) and len(r.output.strip().splitlines()) == 1, r.output
    assert r.output.strip().endswith(": choose another name"), r.output
    assert tree(tmp_path) == before             # the input keeps its bytes, nothing else written
    if kept:
        assert (tmp_path / kept).read_bytes() == before[kept]


def test_a_batch_output_never_overwrites_another_program(tmp_path):
    for name in ("a.nc", "b.nc"):
        (tmp_path / name).write_text(OK)
    before = tree(tmp_path)
    r = run(tmp_path, "a.nc", "b.nc", "--report", "{name}", "--no-sim")
    assert r.exit_code == 2 and "a.nc: error: cannot write HTML report: it is the program, an input" in r.output
    assert tree(tmp_path) == before


@pytest.mark.parametrize("args,message", [
    (["--json", "r.json", "--report", "r.json"], "r.json: error: cannot write HTML report: it is also its JSON report"),
    (["--json", "r.json", "--report", "link.html"], "link.html: error: cannot write HTML report: it is also its JSON report"),
    (["--json", "p.nc.setpoints.csv"], "p.nc.setpoints.csv: error: cannot write JSON report: it is also its setpoints"),
])
def test_two_outputs_are_never_one_file(tmp_path, args, message):
    (tmp_path / "p.nc").write_text(OK)
    os.symlink("r.json", tmp_path / "link.html")
    r = run(tmp_path, "p.nc", "--no-sim", *args)
    assert r.exit_code == 2 and r.output.strip().startswith(message) and \
        len(r.output.strip().splitlines()) == 1, r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.html", "p.nc"]


# ------------------------------------------------------------- item 8: devices and FIFOs
KINDS = {   # output kind -> (its name in out/, arguments beside the program c.nc)
    "csv": ("c.nc.setpoints.csv", ["-o", "out", "--no-sim"]),
    "hal": ("c.nc.setpoints.hal", ["-o", "out", "--no-sim", "--format", "hal"]),
    "npz": ("c.nc.setpoints.npz", ["-o", "out", "--no-sim", "--format", "npz"]),
    "json": ("x.json", ["-o", "out", "--no-sim", "--json", "out/x.json"]),
    "report": ("x.html", ["-o", "out", "--no-sim", "--report", "out/x.html"]),
    "stl": ("x.stl", ["-o", "out", "--stl", "out/x.stl"]),
}
WHAT = {"csv": "setpoints", "hal": "setpoints", "npz": "setpoints", "json": "JSON report",
        "report": "HTML report", "stl": "STL"}


def _valid(kind: str, data: bytes) -> bool:
    """Whether ``data`` is a whole output of ``kind``."""
    if kind in ("csv", "hal"):
        return data.startswith(NO_SIM_LINE.encode() + b"\n") and data.endswith(b"\n") and data.count(b"\n") > 100
    if kind == "npz":
        with np.load(io.BytesIO(data)) as z:
            return len(z["t"]) > 100 and json.loads(str(z["metadata"]))["verdict"] == "OK"
    if kind == "json":
        return json.loads(data)["ok"] is True
    if kind == "report":
        return data.rstrip().endswith(b"</html>")
    n = int.from_bytes(data[80:84], "little")              # binary STL: header, count, 50 B each
    return n > 0 and len(data) == 84 + 50 * n


def _setup(tmp_path) -> Path:
    (tmp_path / "c.nc").write_text(CUT)
    (tmp_path / "out").mkdir()
    return tmp_path / "out"


@pytest.mark.parametrize("linked", [False, True], ids=["device", "link to a device"])
@pytest.mark.parametrize("kind", KINDS)
def test_an_output_on_the_null_device_is_written_into_it(tmp_path, own_tmpdir, kind, linked):
    out = _setup(tmp_path)
    name, args = KINDS[kind]
    if linked:         # as in the issue: ln -s /dev/null x.json (here a null device of our own)
        _mknod(tmp_path / "null", 3)
        os.symlink(tmp_path / "null", out / name)
    else:
        _mknod(out / name, 3)
    r = run(tmp_path, "c.nc", *args)
    assert r.exit_code == 0, r.output
    dev = tmp_path / "null" if linked else out / name
    assert stat.S_ISCHR(dev.lstat().st_mode) and dev.lstat().st_rdev == os.makedev(1, 3)
    assert not linked or os.readlink(out / name) == str(tmp_path / "null")
    others = {"c.nc.setpoints.csv"} if kind in ("json", "report", "stl") else set()
    assert {p.name for p in out.iterdir()} == {name} | others
    assert list(own_tmpdir.iterdir()) == []                      # the staged copy is gone


@pytest.mark.parametrize("kind", KINDS)
def test_an_output_on_a_full_device_fails_and_commits_nothing(tmp_path, own_tmpdir, kind):
    out = _setup(tmp_path)
    name, args = KINDS[kind]
    if kind != "csv":          # an earlier stream keeps its bytes: nothing of the run is committed
        (out / "c.nc.setpoints.csv").write_text("previous\n")
    _mknod(out / name, 7)
    before = tree(out)
    r = run(tmp_path, "c.nc", *args)
    assert r.exit_code == 2, r.output
    assert r.output.strip() == f"out/{name}: error: cannot write {WHAT[kind]}: No space left on device"
    assert tree(out) == before                 # the device stays, nothing else of the run committed
    assert list(own_tmpdir.iterdir()) == []


@pytest.mark.parametrize("kind", KINDS)
def test_an_output_into_a_fifo_is_streamed_to_its_reader(tmp_path, own_tmpdir, kind):
    out = _setup(tmp_path)
    name, args = KINDS[kind]
    fifo = out / name
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()), daemon=True)
    reader.start()
    try:
        r = run(tmp_path, "c.nc", *args)
    finally:
        if reader.is_alive() and not got:       # nothing was written: let the reader end
            with contextlib.suppress(OSError):
                os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
        reader.join(30)
    assert r.exit_code == 0, r.output
    assert stat.S_ISFIFO(fifo.lstat().st_mode)
    assert got and _valid(kind, got[0]), got[:1]
    assert list(own_tmpdir.iterdir()) == []


@pytest.mark.parametrize("kind", KINDS)
def test_an_output_linked_to_an_input_is_refused(tmp_path, kind):
    out = _setup(tmp_path)
    name, args = KINDS[kind]
    os.symlink(tmp_path / "c.nc", out / name)
    before = tree(tmp_path)
    r = run(tmp_path, "c.nc", *args)
    assert r.exit_code == 2, r.output
    assert r.output.strip().startswith(f"out/{name}: error: cannot write {WHAT[kind]}: it is the program ")
    assert tree(tmp_path) == before


@pytest.mark.parametrize("kind", KINDS)
def test_an_output_on_a_socket_is_refused(tmp_path, kind):
    import socket
    out = _setup(tmp_path)
    name, args = KINDS[kind]
    s = socket.socket(socket.AF_UNIX)
    try:
        s.bind(str(out / name))
    except OSError:
        pytest.skip("socket path too long here")
    finally:
        s.close()
    r = run(tmp_path, "c.nc", *args)
    assert r.exit_code == 2 and f"out/{name}: error: cannot write {WHAT[kind]}: it is a socket" in r.output
    assert stat.S_ISSOCK((out / name).lstat().st_mode)


# a full disk and a read-only folder: small tmpfs mounts in a private mount namespace, every
# output kind in one process there
MOUNT_DRIVER = r'''
import json, os, sys, tempfile
from click.testing import CliRunner
from orthoglide_cam.cli import main
results = {}
for key, args in json.loads(sys.argv[1]).items():
    r = CliRunner().invoke(main, ["c.nc", *args])
    results[key] = (r.exit_code, r.output, sorted(os.listdir(key.split("/")[0])))
# an output into a device, staged in a full temporary folder
tempfile.tempdir = "full"
r = CliRunner().invoke(main, ["c.nc", "--check", "--no-sim", "--json", "null"])
results["staging"] = (r.exit_code, r.output, sorted(os.listdir("full")))
print(json.dumps(results))
'''


def test_full_disk_and_read_only_folder_for_every_output_kind(tmp_path):
    if shutil.which("unshare") is None or subprocess.run(["unshare", "-rm", "true"]).returncode:
        pytest.skip("no private mount namespace (unshare) here")
    (tmp_path / "c.nc").write_text(CUT)
    (tmp_path / "full").mkdir()
    (tmp_path / "ro").mkdir()
    (tmp_path / "driver.py").write_text(MOUNT_DRIVER)
    try:
        os.mknod(tmp_path / "null", 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    except PermissionError:
        os.symlink("/dev/null", tmp_path / "null")
    runs = {}
    for folder in ("full", "ro"):       # only the output of that kind in the mount
        for kind, (name, _) in KINDS.items():
            fmt = ["--format", kind] if kind in ("hal", "npz") else []
            runs[f"{folder}/{kind}"] = {
                "json": ["--check", "--no-sim", "--json", f"{folder}/{name}"],
                "report": ["--check", "--no-sim", "--report", f"{folder}/{name}"],
                "stl": ["--check", "--stl", f"{folder}/{name}"]}.get(kind, ["-o", folder, "--no-sim", *fmt])
    script = ("mount -t tmpfs -o size=64k tmpfs full && mount -t tmpfs -o ro,size=64k tmpfs ro && "
              "(dd if=/dev/zero of=full/filler bs=4k 2>/dev/null; true) && exec "
              f"{shlex.quote(sys.executable)} driver.py {shlex.quote(json.dumps(runs))}")
    r = subprocess.run(["unshare", "-rm", "sh", "-c", script], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stderr
    results = json.loads(r.stdout.strip().splitlines()[-1])
    for kind, (name, _) in KINDS.items():
        code, output, left = results[f"full/{kind}"]
        assert code == 2 and output.strip() == f"full/{name}: error: cannot write {WHAT[kind]}: No space left on device", \
            (kind, output)
        assert left == ["filler"], (kind, left)                   # the partial file removed at once
        code, output, left = results[f"ro/{kind}"]
        assert code == 2 and output.strip() == f"ro/{name}: error: cannot write {WHAT[kind]}: Read-only file system", \
            (kind, output)
        assert left == []
    code, output, left = results["staging"]
    assert code == 2 and output.strip().startswith("null: error: cannot write JSON report: No space left on device "
                                                   "(staged in full to be streamed into the character device)"), output
    assert left == ["filler"]


# ------------------------------------------------------------------- item 9: stale outputs
def _earlier(folder: Path, program: str, formats=("csv", "hal", "npz")):
    folder.mkdir(exist_ok=True)
    for fmt in formats:
        (folder / f"{program}.setpoints.{fmt}").write_text(f"an earlier run's {fmt}\n")


def _earlier_finding(rep) -> dict:
    [f] = [f for f in rep["findings"] if f["code"] == "EARLIER_OUTPUT"]
    return f


def test_check_of_a_not_ok_program_removes_every_earlier_setpoint_file(tmp_path):
    out = tmp_path / "out"
    _earlier(out, NOT_OK.name)
    r = run(tmp_path, NOT_OK, "--check", "--no-sim", "-o", "out", "--json", "r.json")
    assert r.exit_code == 1, r.output
    assert list(out.iterdir()) == []
    f = _earlier_finding(json.loads((tmp_path / "r.json").read_text()))
    assert f["severity"] == "info"
    for fmt in ("csv", "hal", "npz"):
        assert f"out/{NOT_OK.name}.setpoints.{fmt} (--check writes no setpoints)" in f["message"]
    assert "EARLIER_OUTPUT" in r.output


def test_a_not_ok_run_in_another_format_removes_the_earlier_files(tmp_path):
    out = tmp_path / "out"
    _earlier(out, NOT_OK.name, ("csv", "npz"))
    r = run(tmp_path, NOT_OK, "--no-sim", "-o", "out", "--format", "hal", "--json", "r.json")
    assert r.exit_code == 1 and list(out.iterdir()) == [], r.output
    msg = _earlier_finding(json.loads((tmp_path / "r.json").read_text()))["message"]
    assert f"out/{NOT_OK.name}.setpoints.csv (no setpoints for a verdict NOT OK)" in msg
    assert f"out/{NOT_OK.name}.setpoints.npz (no setpoints for a verdict NOT OK)" in msg


def test_an_ok_run_leaves_only_its_own_stream(tmp_path):
    """An OK run writing HAL removes the earlier CSV and NPZ of the program (an older program's,
    perhaps forced through a NOT OK verdict); --check of an OK program writes none and removes all."""
    out = tmp_path / "out"
    (tmp_path / "p.nc").write_text(OK)
    _earlier(out, "p.nc")
    _earlier(out, "other.nc")                    # another program's files are not touched
    r = run(tmp_path, "p.nc", "--no-sim", "-o", "out", "--format", "hal", "--json", "r.json")
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in out.iterdir()) == ["other.nc.setpoints.csv", "other.nc.setpoints.hal",
                                                     "other.nc.setpoints.npz", "p.nc.setpoints.hal"]
    assert (out / "p.nc.setpoints.hal").read_text().startswith(NO_SIM_LINE)
    msg = _earlier_finding(json.loads((tmp_path / "r.json").read_text()))["message"]
    assert "out/p.nc.setpoints.csv (this run writes HAL)" in msg and "out/p.nc.setpoints.npz" in msg
    r = run(tmp_path, "p.nc", "--no-sim", "-o", "out", "--check")
    assert r.exit_code == 0 and not (out / "p.nc.setpoints.hal").exists(), r.output
    assert "out/p.nc.setpoints.hal (--check writes no setpoints)" in r.output
    # nothing earlier: no finding
    r = run(tmp_path, "p.nc", "--no-sim", "-o", "out", "--check")
    assert r.exit_code == 0 and "EARLIER_OUTPUT" not in r.output


def test_stl_with_nothing_to_simulate_removes_the_earlier_stl(tmp_path):
    (tmp_path / "p.nc").write_text(RAPIDS)
    (tmp_path / "p.stl").write_bytes(b"solid earlier\nendsolid earlier\n")
    r = run(tmp_path, "p.nc", "--check", "--stl", "p.stl", "--json", "r.json")
    assert r.exit_code == 0, r.output
    assert not (tmp_path / "p.stl").exists()
    rep = json.loads((tmp_path / "r.json").read_text())
    assert "stl" not in rep["outputs"]
    assert "an earlier run's p.stl (nothing was simulated)" in _earlier_finding(rep)["message"]


def test_an_earlier_file_is_removed_only_when_it_holds_an_output(tmp_path):
    """A FIFO, a link to a device or an input at a setpoint name holds no earlier stream: kept,
    and no finding; a link to an earlier file is removed (the link, not its target)."""
    out = tmp_path / "out"
    out.mkdir()
    (tmp_path / "p.nc").write_text(OK)
    os.mkfifo(out / "p.nc.setpoints.hal")
    (tmp_path / "m.toml").write_text(MACHINE)
    os.symlink(tmp_path / "m.toml", out / "p.nc.setpoints.npz")      # the machine file: an input
    r = run(tmp_path, "p.nc", "--no-sim", "-o", "out", "--check", "--machine", "m.toml")
    assert r.exit_code == 0 and "EARLIER_OUTPUT" not in r.output, r.output
    assert stat.S_ISFIFO((out / "p.nc.setpoints.hal").lstat().st_mode)
    assert (tmp_path / "m.toml").read_text() == MACHINE and (out / "p.nc.setpoints.npz").is_symlink()
    (tmp_path / "old.csv").write_text("earlier\n")
    os.symlink(tmp_path / "old.csv", out / "p.nc.setpoints.csv")
    r = run(tmp_path, "p.nc", "--no-sim", "-o", "out", "--check", "--machine", "m.toml")
    assert r.exit_code == 0 and "EARLIER_OUTPUT" in r.output, r.output
    assert not (out / "p.nc.setpoints.csv").is_symlink() and (tmp_path / "old.csv").exists()


def test_an_earlier_file_in_a_read_only_folder_is_a_warning(tmp_path, monkeypatch):
    from orthoglide_cam import job
    from orthoglide_cam.job import JobOptions, run_job
    monkeypatch.setattr(job, "_removable", lambda p: False)
    (tmp_path / "p.nc").write_text(OK)
    _earlier(tmp_path, "p.nc", ("hal",))
    res = run_job(tmp_path / "p.nc", JobOptions(simulate=False, write_setpoints=False))
    [f] = [f for f in res.findings if f.code == "EARLIER_OUTPUT"]
    assert f.severity == "warning" and "cannot be removed" in f.message and "do not use it" in f.message
    assert res.ok and (tmp_path / "p.nc.setpoints.hal").exists()


# --------------------------------------------------------- item 10: what an interrupt leaves
DRIVER = r'''
import os, sys, time
from orthoglide_cam import cli, job
marker, target = sys.argv[1:3]
real_reports, real_print = job.write_reports, cli._print_results

def write_reports(res, *a, **k):          # the slow program waits here, its outputs staged
    if res.program_path.endswith("slow.nc"):
        open(marker, "w").close()
        time.sleep(120)
    return real_reports(res, *a, **k)

def print_results(*a, **k):               # one program: interrupted after its commit
    if target == "print":
        open(marker, "w").close()
        time.sleep(120)
    return real_print(*a, **k)
job.write_reports, cli._print_results = write_reports, print_results
sys.argv = ["orthoglide-post", *sys.argv[3:]]
from orthoglide_cam.console import main
main()
'''


def _wait(pred, timeout):
    return wait_until(pred, timeout, 0.05)


def _interrupt(tmp_path, target, args, ready):
    (tmp_path / "driver.py").write_text(DRIVER)
    marker = tmp_path / "marker"
    p = subprocess.Popen([sys.executable, "driver.py", str(marker), target, *args], cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert _wait(lambda: marker.exists() and ready(), 120), "the run never got there"
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    return p.returncode, out, err


def test_an_interrupted_batch_says_what_was_committed_and_prints_the_finished_verdicts(tmp_path):
    (tmp_path / "fast.nc").write_text(OK)
    (tmp_path / "slow.nc").write_text(OK)
    out = tmp_path / "out"
    code, stdout, err = _interrupt(
        tmp_path, "batch", ["fast.nc", "slow.nc", "-o", "out", "--no-sim", "--json", "out/{name}.json"],
        lambda: (out / "fast.nc.json").exists())
    assert code == 130, err
    assert err.strip() == ("interrupted (SIGTERM): committed before it: fast.nc: written "
                           "out/fast.nc.setpoints.csv, out/fast.nc.json; nothing written for slow.nc"), err
    assert stdout.startswith("fast.nc: OK\n") and "slow.nc" not in stdout, stdout
    assert sorted(p.name for p in out.iterdir()) == ["fast.nc.json", "fast.nc.setpoints.csv"]
    assert not any(TEMP_RE.match(p.name) for p in tmp_path.rglob("*"))


def test_an_interrupt_after_the_commit_says_what_was_written(tmp_path):
    (tmp_path / "p.nc").write_text(OK)
    code, stdout, err = _interrupt(tmp_path, "print", ["p.nc", "-o", "out", "--no-sim"],
                                   lambda: (tmp_path / "out" / "p.nc.setpoints.csv").exists())
    assert code == 130, err
    assert err.strip() == "interrupted (SIGTERM): committed before it: p.nc: written out/p.nc.setpoints.csv", err
