"""Every row of the README's bad-input table: the input, the message users see, the exit code."""
import os
import re
import shlex
import shutil
import stat
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from orthoglide_cam.cli import main

ROOT = Path(__file__).resolve().parents[1]

PROGRAMS = {   # file name in the README -> its content (bytes)
    "binary.nc": b"G0 X1\x00\n",
    "latin1.nc": b"G0 X1 (caf\xe9)\nM2\n",
    "empty.nc": b"",
    "unknown.nc": b"G21\nG12 X1\nM2\n",
    "number.nc": b"G21\nG1 X1.2.3 F100\nM2\n",
    "absurd.nc": b"G21\nG1 X1000000000000000000000 F100\nM2\n",
    "div0.nc": b"G21\nG1 X[1/0] F10\nM2\n",
    "arc.nc": b"G21\nG0 X0 Y0\nG2 X10 Y0 I3 J0 F100\nM2\n",
    "zeroarc.nc": b"G21\nG0 X0 Y0\nG2 X0 Y0 I0 J0 F100\nM2\n",
    "nofeed.nc": b"G21\nG1 X10\nM2\n",
    "named.nc": b"G21\n#<_u> = [#<_never> + 1]\nM2\n",
    "loop.nc": b"G21\no100 while [1]\nG0 X1\no100 endwhile\nM2\n",
    "nosub.nc": b"G21\no<nosuch> call\nM2\n",
    "comments.nc": b"(a title)\n; and a note\n",
    "mac.nc": b"G21 G90\rG0 X1 Y1\rM2\r",
    "long.nc": b"G21\nG0 X1 (" + b"x" * 70000 + b")\nM2\n",
    "deep.nc": b"G21\nG0 X" + b"[" * 500 + b"1" + b"]" * 500 + b"\nM2\n",
    "nested.nc": b"G21\no1 while [1]\no2 repeat [999]\nG0 X1\no2 endrepeat\no1 endwhile\nM2\n",
    "print.gcode": b"G21\nM104 S200\nG1 X10 Y10 E1.5 F1200\n",
    # issue #29 D: what rs274 says, made visible
    "utf32.nc": "G21\nG0 X1\nM2\n".encode("utf-32"),
    "ctrl.nc": b"G21\nG0 X1\x01\nM2\n",
    "wide.nc": "G21\nG0 X\uff11\uff10\nM2\n".encode(),
    "exp.nc": b"G21\nG1 X1e300 F100\nM2\n",
}
MACHINES = {   # README row -> machine file content
    "wrong type": b'[joints]\nvelocity_mm_s = "fast"\n',
    "missing key": b'[[tools]]\nshape = "flat"\n',
    "unknown key": b"[joint]\nvelocity_mm_s = 3\n",
    "not TOML": b"x = = 1\n",
    "nested too deep": b"x = " + b"[" * 5000 + b"]" * 5000 + b"\n",
    "impossible geometry": b"[design]\nleg_length_mm = 150\n",
    "psi bounds reversed": b"[design]\npsi_bounds = [2.0, 0.5]\n",
    "limits <= 0": b"[joints]\nacceleration_mm_s2 = [1000, 0, 1000]\n",
    "servo rate out of range": b"[planning]\nservo_rate_hz = 1e12\n",
    "tool number twice": b"[[tools]]\nnumber = 1\n[[tools]]\nnumber = 1\n",
    "negative holder length": b"[[tools]]\nnumber = 1\nholder_diameter_mm = 20\nholder_length_mm = -5\n",
    "tool size out of range": b"[[tools]]\nnumber = 1\ndiameter_mm = 1e-300\n",
}
PART = b"G21 G90\nG0 X0 Y0 Z5\nG1 X10 F600\nM2\n"
CASES = {   # README row -> (files, arguments) for rows that need more than one program
    "setpoint stream too large": ({"dwell.nc": b"G21 G90\nG0 X0 Y0 Z5\nG1 X10 F600\nG4 P36000000\nM2\n"},
                                  ["dwell.nc", "--no-sim"]),
    "arcs of too many turns": ({"helix.nc": b"G21 G90\nG0 X0 Y0 Z5\nG1 X5 F600\nM3 S1000\n"
                                            b"G2 X5 Y0 Z-5 I-5 J0 P100000\nM2\n"}, ["helix.nc"]),
    "option out of range or NaN": ({}, ["ok.nc", "--rate", "1e-20", "--check"]),
    "--stl without the simulation": ({}, ["ok.nc", "--no-sim", "--stl", "part.stl"]),
    # issue #29 D: one clean line, never a Python message
    "--canon with an output": ({}, ["ok.nc", "--canon", "--report", "r.html"]),
    "stock out of range": ({}, ["ok.nc", "--check", "--stock=-1e300,0,0,10,10,10"]),
    "stock or design mesh not a solid": ({"open.stl": b"open".ljust(80) + (1).to_bytes(4, "little") + bytes(12)
                                          + struct.pack("<9f", 0, 0, 0, 10, 0, 0, 0, 10, 0) + bytes(2)},
                                         ["ok.nc", "--check", "--stock", "open.stl"]),
    "STL neither binary nor text": ({"bad.stl": b"\xff\xfe\x00garbage not an stl"},
                                    ["ok.nc", "--check", "--stock", "bad.stl"]),
    "tool table: tool twice": ({"t.tbl": b"T1 P1 D6\nT1 P2 D8\n"}, ["ok.nc", "--check", "--tool-table", "t.tbl"]),
    "tool table: fractional tool number": ({"t.tbl": b"T1.5 P1 D6\n"}, ["ok.nc", "--check", "--tool-table", "t.tbl"]),
    "side file nested too deep": ({"part.nc": PART, "part.camotics.json": b"[" * 100000 + b"]" * 100000},
                                  ["part.nc", "--check"]),
    "side file: bounds not 3 numbers": ({"part.nc": PART, "part.camotics.json": b'{"tools": {"1": {"shape": "cylindrical", '
                                         b'"diameter": 6, "length": 30}}, "workpiece": {"automatic": false, '
                                         b'"bounds": {"min": [0, 0], "max": [1, 1, 1, 1]}}}'}, ["part.nc", "--check"]),
    "side file: tool twice": ({"part.nc": PART, "part.camotics.json": b'{"tools": {"1": {"shape": "cylindrical", '
                               b'"diameter": 6, "length": 30}, "01": {"shape": "ballnose", "diameter": 3, '
                               b'"length": 30}}}'}, ["part.nc", "--check"]),
    "side file: bad tool": ({"part.nc": PART, "part.camotics.json": b'{"tools": {"1": {"shape": "cylindrical"}}}'},
                            ["part.nc", "--check"]),
    "side file not a JSON object": ({"part.nc": PART, "part.camotics.json": b"[]"}, ["part.nc", "--check"]),
    "side file not text": ({"part.nc": PART, "part.camotics.json": b"\xff\xfe\x00"}, ["part.nc", "--check"]),
    "tool option out of range": ({}, ["ok.nc", "--tool", "1:flat:1e7", "--check"]),
    "side file: tool size out of range": ({"part.nc": PART, "part.camotics.json": b'{"tools": {"1": {"shape": '
                                           b'"cylindrical", "diameter": 6, "length": 500}}}'}, ["part.nc", "--check"]),
    # issue #29 C: nothing unbounded
    "program not a regular file": ({}, ["/dev/zero", "--check", "--no-sim"]),
    "input file not a regular file": ({}, ["ok.nc", "--check", "--tool-table", "/dev/zero"]),
    "input file over its size limit": ({"m.toml": b"#" * 5_000_000}, ["ok.nc", "--check", "--machine", "m.toml"]),
    "canned cycle repeats": ({"holes.nc": b"G21 G90 G17\nG0 X0 Y0 Z5\nM3 S1000\n"
                                          b"G91 G81 X0.01 Z-1 R1 F100 L100000000\nG90 G80\nM2\n"},
                             ["holes.nc", "--check", "--no-sim"]),
    "rotary axes of too many turns": ({"spin.nc": b"G21 G90\nT1 M6\nM3 S10000\nG0 X0 Y0 Z5\nG1 F100 C3600000\nM2\n"},
                                      ["spin.nc", "--check", "--machine", str(ROOT / "samples" / "machine-5axis.toml")]),
    "jerk filter samples": ({"long.nc": b"G21 G90\nG0 X0 Y0 Z5\nM3 S1000\nG1 X50 F100\nM2\n"},
                            ["long.nc", "--no-sim", "--rate", "1e6"]),
}


def readme_rows():
    text = (ROOT / "docs" / "reference.md").read_text()
    table = text.split("## Bad input", 1)[1].split("\n\n", 2)[2]
    rows = []
    for line in table.splitlines():
        m = re.match(r"\|\s*([^|]+?)\s*\|\s*(.+?)\s*\|\s*(\d)\s*\|$", line)
        if m and m.group(1) != "bad input":
            rows.append((m.group(1), m.group(2), int(m.group(3))))
    return rows


ROWS = readme_rows()


def test_table_covers_every_class():
    assert len(ROWS) >= 20
    named = {r[0] for r in ROWS}
    for cls in ("missing file", "binary file", "wrong encoding", "empty program", "unknown code",
                "malformed number", "absurd value", "arc radius mismatch", "zero-length arc",
                "feed missing or zero", "parameter used before set", "runaway loop",
                "missing subroutine file", "impossible geometry", "psi bounds reversed", "limits <= 0"):
        assert cls in named


LONG = "x" * 245 + ".nc"     # its setpoint file's name is 262 bytes, over the usual 255


def _unshare_mount(tmp_path, folder, mount_opts, args):
    """The command in a private mount namespace with a small tmpfs on ``folder`` (read-only or
    nearly full file systems without touching the machine's mounts); None where not possible."""
    if shutil.which("unshare") is None or subprocess.run(["unshare", "-rm", "true"]).returncode:
        return None
    (tmp_path / folder).mkdir()
    script = (f"mount -t tmpfs -o {mount_opts} tmpfs {folder} && exec {shlex.quote(sys.executable)} "
              "-m orthoglide_cam " + " ".join(map(shlex.quote, args)))
    return subprocess.run(["unshare", "-rm", "sh", "-c", script], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})


WRITE_ROWS = {   # README row -> (setup, arguments); the program ok.nc is in the current folder
    "two programs of the same name in one batch": (
        lambda t: ((t / "d1").mkdir(), (t / "d1" / "part.nc").write_text(OK), (t / "part.nc").write_text(OK)),
        ["d1/part.nc", "part.nc", "-o", "out", "--no-sim"]),
    "`-o` naming a file": (lambda t: (t / "out.txt").write_text("x"), ["ok.nc", "-o", "out.txt", "--no-sim"]),
    "`machine --report` not writable": (lambda t: (t / "out").mkdir(), ["machine", "--report", "out"]),
    "`--stl` naming a folder": (lambda t: (t / "out").mkdir(), ["ok.nc", "--check", "--stl", "out"]),
    "output name too long": (lambda t: (t / LONG).write_text(OK), [LONG, "--no-sim"]),
    # issue #29: outputs that would destroy an input or each other, outputs on devices
    "an output that is an input": (lambda t: (t / "m.toml").write_text('[machine]\nname = "m"\n'),
                                   ["ok.nc", "--machine", "m.toml", "--json", "m.toml", "--no-sim"]),
    "an output where an input goes": (lambda t: None, ["ok.nc", "--json", "ok.camotics.json", "--check"]),
    "two outputs in one file": (lambda t: None, ["ok.nc", "--json", "r.json", "--report", "r.json", "--no-sim"]),
    "an output on a full device": (lambda t: _device(t / "full", 7), ["ok.nc", "--json", "full", "--check", "--no-sim"]),
    "an output on a socket": (lambda t: _socket(t / "sock"), ["ok.nc", "--json", "sock", "--check", "--no-sim"]),
}


def _device(path, minor):
    """A character device of the memory driver (1: 3 null, 7 full) at ``path``: made here as root
    (a regression then replaces this node, never the machine's /dev/full), else a link to it."""
    try:
        os.mknod(path, 0o666 | stat.S_IFCHR, os.makedev(1, minor))
    except PermissionError:
        os.symlink({3: "/dev/null", 7: "/dev/full"}[minor], path)


def _socket(path):
    import socket
    s = socket.socket(socket.AF_UNIX)
    s.bind(str(path))
    s.close()
MOUNT_ROWS = {   # README row -> (folder, tmpfs options, arguments)
    "read-only folder": ("ro", "ro,size=64k", ["ok.nc", "-o", "ro", "--no-sim"]),
    # 10 kHz: about 80,000 rows, 4 MB, in a 256 kB file system
    "full disk": ("full", "size=256k", ["ok.nc", "-o", "full", "--no-sim", "--rate", "10000"]),
}
OK = "G21 G90\nG0 X0 Y0 Z5\nG1 X10 F600\nM2\n"
STDOUT_ROWS = {"stdout full or closed": "/dev/full"}   # README row -> where the command's stdout goes


def _stdout_row(tmp_path, target):
    """The console script with its stdout on ``target`` (a broken stdout is the process's, not
    click's): None where that device is missing."""
    try:
        if not stat.S_ISCHR(os.stat(target).st_mode):
            return None
    except OSError:
        return None
    with open(target, "w") as out:
        return subprocess.run([sys.executable, "-m", "orthoglide_cam", "ok.nc", "--check", "--no-sim"],
                              cwd=tmp_path, stdout=out, stderr=subprocess.PIPE, text=True, timeout=120,
                              env={**os.environ, "PYTHONPATH": str(ROOT)})


@pytest.mark.parametrize("cls,message,code", ROWS, ids=[r[0] for r in ROWS])
def test_readme_row(tmp_path, cls, message, code):
    m = re.search(r"`([^`]+)`$", message) or re.search(r"`([^`]+)`", message)
    expected = m.group(1) if m else None
    ok = tmp_path / "ok.nc"
    ok.write_text(OK)
    args = ["--check", "--no-sim", "--max-loop-iterations", "1000", "--max-lines", "20000"]
    if cls in STDOUT_ROWS:
        r = _stdout_row(tmp_path, STDOUT_ROWS[cls])
        if r is None:
            pytest.skip(f"no {STDOUT_ROWS[cls]} here")
        assert (r.returncode, r.stderr.strip()) == (code, expected), r.stderr
        return
    if cls in MOUNT_ROWS:
        folder, mount_opts, args = MOUNT_ROWS[cls]
        r = _unshare_mount(tmp_path, folder, mount_opts, args)
        if r is None:
            pytest.skip("no private mount namespace (unshare) here")
        assert r.returncode == code, r.stderr
        assert r.stderr.strip() == expected, r.stderr
        assert [f.name for f in (tmp_path / folder).iterdir()] == []   # nothing half-written
        return
    if cls in WRITE_ROWS:
        setup, args = WRITE_ROWS[cls]
        setup(tmp_path)
    elif cls.startswith("machine file") or cls in MACHINES or cls in ("impossible geometry",
                                                                     "psi bounds reversed", "limits <= 0"):
        key = cls.replace("machine file: ", "")
        (tmp_path / "m.toml").write_bytes(MACHINES[key])
        args = [str(ok), "--machine", "m.toml", *args]
    elif cls in CASES:
        files, args = CASES[cls]
        for name, data in files.items():
            (tmp_path / name).write_bytes(data)
    elif cls == "missing file":
        args = ["nope.nc", *args]
    elif cls == "bad option value":
        args = [str(ok), "--origin", "1,2", *args]
    elif cls == "unreachable point in the program":
        (tmp_path / "far.nc").write_text("G21 G90\nG0 X0 Y0 Z5\nG1 X300 F600\nM2\n")
        args = ["far.nc", *args]
    else:
        name = expected.split(":")[0]
        (tmp_path / name).write_bytes(PROGRAMS[name])
        args = [name, *args]
    before = sorted(f.name for f in tmp_path.rglob("*"))
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        r = CliRunner().invoke(main, args)
    finally:
        os.chdir(cwd)
    assert r.exit_code == code, r.output
    assert "Traceback" not in r.output
    if code == 2:
        # '...' in the README stands for text left out
        want = ".*".join(map(re.escape, expected.split("...")))
        assert re.search(want, r.output), (expected, r.output)
        assert len(r.output.strip().splitlines()) == 1
        assert sorted(f.name for f in tmp_path.rglob("*")) == before     # nothing written
    else:
        assert "OUT_OF_WORKSPACE" in r.output and "line 3" in r.output
