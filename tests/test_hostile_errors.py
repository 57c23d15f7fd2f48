"""Issue #29, section D: hostile inputs and outputs end in one clean line and the right exit code,
messages say what LinuxCNC's rs274 says, and G64 P without Q sets the naive-CAM tolerance as rs274
does. Each class is tested beyond the issue's example.

Item 14: a broken stdout (full, closed, its reader gone), deeply nested TOML and JSON, ``machine
--report`` that cannot be written, absurd stock sizes, CAMotics bounds of the wrong length, open,
non-manifold or NaN meshes, an STL neither binary nor text, a program from a pipe.
Item 15: exponents, UTF-32, non-ASCII digits and letters, control characters, a TOML byte order
mark, tools given twice or with a fractional number, ``--canon`` with an output, the side file
named once. Item 16: SET_NAIVECAM_TOLERANCE and the collinear merge under G64 P/Q.
"""
import json
import os
import re
import shlex
import shutil
import stat
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from orthoglide_cam import canon, gcode
from orthoglide_cam.errors import GCodeError
from orthoglide_cam.machine import Machine
from orthoglide_cam.path import toolpath
from conftest import invoke_in

ROOT = Path(__file__).resolve().parents[1]
OK = "G21 G90\nG0 X0 Y0 Z5\nG1 X10 F600\nM2\n"
RS274 = shutil.which("rs274")


def cli(tmp_path, *args):
    """The command in-process in ``tmp_path``: (exit code, output)."""
    r = invoke_in(tmp_path, *args)
    return r.exit_code, r.output


def one_clean_line(code, out, want_code=2, *pieces):
    assert code == want_code, out
    assert "Traceback" not in out and "internal error" not in out, out
    lines = out.strip().splitlines()
    assert len(lines) == 1, out
    for p in pieces:
        assert p in lines[0], (p, out)
    return lines[0]


def command(args, cwd, **kw):
    """The console script (``python -m orthoglide_cam``): the process around the CLI."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "orthoglide_cam", *map(str, args)], cwd=cwd, env=env,
                          timeout=120, **kw)


@pytest.fixture
def ok(tmp_path):
    (tmp_path / "ok.nc").write_text(OK)
    return tmp_path


# ------------------------------------------------------------------ 14: stdout and stderr broken
def _full_device():
    try:
        return stat.S_ISCHR(os.stat("/dev/full").st_mode)
    except OSError:
        return False


STDOUT_RUNS = {      # what writes to stdout: the summary, --canon, --json, the machine command
    "summary": ["ok.nc", "--check", "--no-sim"],
    "canon": ["ok.nc", "--canon"],
    "json": ["ok.nc", "--check", "--no-sim", "--json"],
    "machine": ["machine"],
}


@pytest.mark.skipif(not _full_device(), reason="no /dev/full")
@pytest.mark.parametrize("what", sorted(STDOUT_RUNS))
def test_stdout_full_is_one_line_exit_2(ok, what):
    with open("/dev/full", "w") as full:
        r = command(STDOUT_RUNS[what], ok, stdout=full, stderr=subprocess.PIPE, text=True)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip() == "error: cannot write to stdout: No space left on device", r.stderr


@pytest.mark.parametrize("what", sorted(STDOUT_RUNS))
def test_stdout_closed_is_one_line_exit_2(ok, what):
    r = command(STDOUT_RUNS[what], ok, stderr=subprocess.PIPE, text=True, preexec_fn=lambda: os.close(1))
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip() == "error: cannot write to stdout: Bad file descriptor (the stream is closed)"


def test_stdout_closed_with_nothing_to_print_is_fine(ok):
    # -q and an OK verdict print nothing: a closed stdout loses nothing
    r = command(["ok.nc", "--check", "--no-sim", "-q"], ok, stderr=subprocess.PIPE, text=True,
                preexec_fn=lambda: os.close(1))
    assert r.returncode == 0 and r.stderr == ""


def test_closed_stdout_is_never_reused_for_a_file(ok):
    # descriptor 1 closed: the first file opened would become stdout; the command fills it with
    # /dev/null first, so the setpoint file gets only its own rows
    r = command(["ok.nc", "--no-sim", "-q"], ok, stderr=subprocess.PIPE, text=True,
                preexec_fn=lambda: os.close(1))
    assert r.returncode == 0, r.stderr
    text = (ok / "ok.nc.setpoints.csv").read_text()
    assert text.startswith("t,") or text.startswith("#"), text[:200]
    assert "ok.nc: OK" not in text


@pytest.mark.parametrize("what", sorted(STDOUT_RUNS))
def test_stdout_reader_gone_is_quiet_exit_141(ok, what):
    """``| head``: the reader went away; the command ends quietly, as a Unix tool ended by
    SIGPIPE (exit 141 = 128 + 13), never 1 (unsafe) nor a traceback."""
    rd, wr = os.pipe()
    os.close(rd)
    try:
        r = command(STDOUT_RUNS[what], ok, stdout=wr, stderr=subprocess.PIPE, text=True)
    finally:
        os.close(wr)
    assert r.returncode == 141, r.stderr
    assert r.stderr == ""


def test_stderr_closed_or_full_keeps_the_exit_code(ok):
    r = command(["nope.nc"], ok, stdout=subprocess.PIPE, preexec_fn=lambda: os.close(2))
    assert r.returncode == 2 and r.stdout == b""
    if _full_device():
        with open("/dev/full", "w") as full:
            r = command(["nope.nc"], ok, stdout=subprocess.PIPE, stderr=full)
        assert r.returncode == 2 and r.stdout == b""
        with open("/dev/full", "w") as full:
            r = command(["ok.nc", "--check", "--no-sim"], ok, stdout=subprocess.PIPE, stderr=full)
        assert r.returncode == 0 and b"ok.nc: OK" in r.stdout


# ------------------------------------------------------------------- 14: nesting, sizes, meshes
@pytest.mark.parametrize("depth,body", [
    (5000, "x = " + "[" * 5000 + "]" * 5000),
    (5000, "[joints]\nvelocity_mm_s = " + "[" * 5000 + "1" + "]" * 5000),
    (3000, "[machine]\nname = " + "{a = " * 3000 + "1" + "}" * 3000),
    (100000, "x = " + "[" * 100000),            # unclosed as well
])
def test_deep_toml(ok, depth, body):
    (ok / "m.toml").write_text(body + "\n")
    code, out = cli(ok, "ok.nc", "--check", "--no-sim", "--machine", "m.toml")
    assert one_clean_line(code, out) == "m.toml: error: not valid TOML: arrays or inline tables nested too deeply"
    code, out = cli(ok, "machine", "--machine", "m.toml")
    one_clean_line(code, out, 2, "m.toml: error: not valid TOML")


@pytest.mark.parametrize("text", ["[" * 100000 + "]" * 100000, '{"a":' * 50000 + "1" + "}" * 50000,
                                  '{"tools": ' + "[" * 20000])
def test_deep_json_side_file_and_stock(ok, text):
    (ok / "ok.camotics.json").write_text(text)
    code, out = cli(ok, "ok.nc", "--check", "--no-sim")
    assert one_clean_line(code, out) == "ok.camotics.json: error: not valid JSON: arrays or objects nested too deeply"
    (ok / "ok.camotics.json").unlink()
    (ok / "s.camotics.json").write_text(text)
    code, out = cli(ok, "ok.nc", "--check", "--no-sim", "--stock", "s.camotics.json")
    one_clean_line(code, out, 2, "s.camotics.json: error: not valid JSON: arrays or objects nested too deeply")


def test_machine_report_not_writable(ok):
    (ok / "folder").mkdir()
    code, out = cli(ok, "machine", "--report", "folder")
    assert one_clean_line(code, out) == "folder: error: cannot write machine page: it is a folder"
    (ok / "file").write_text("x")
    code, out = cli(ok, "machine", "--report", "file/m.html")
    one_clean_line(code, out, 2, "file/m.html: error: cannot write machine page: ", "is a file")
    if Path("/proc/self").is_dir():      # a folder no file can be created in
        code, out = cli(ok, "machine", "--report", "/proc/x.html", "--resolution", "50")
        one_clean_line(code, out, 2, "/proc/x.html: error: cannot write machine page: ")


def _unshare_ok():
    return shutil.which("unshare") is not None and subprocess.run(["unshare", "-rm", "true"]).returncode == 0


@pytest.mark.skipif(not _unshare_ok(), reason="no private mount namespace (unshare) here")
def test_machine_report_on_a_full_disk(ok):
    """A tmpfs of 64 kB in a private mount namespace: the page (about 1 MB) does not fit."""
    (ok / "full").mkdir()
    script = (f"mount -t tmpfs -o size=64k tmpfs full && exec {shlex.quote(sys.executable)} -m orthoglide_cam "
              "machine --report full/m.html --resolution 50")
    r = subprocess.run(["unshare", "-rm", "sh", "-c", script], cwd=ok, capture_output=True, text=True,
                       timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip() == "full/m.html: error: cannot write machine page: No space left on device"
    assert r.stdout == ""


@pytest.mark.parametrize("tool", ["1:flat:1e300", "1:ball:1e300", "1:bull:6:1e300", "1:drill:1e300",
                                  "1:flat:inf", "1:flat:1e20"])
def test_absurd_tool_option(ok, tool):
    code, out = cli(ok, "ok.nc", "--check", "--tool", tool)
    one_clean_line(code, out, 2, f"--tool {tool}")


@pytest.mark.parametrize("row", ["T1 P1 D1e300 Z0", "T1 P1 D1e20", "T1 P1 D1e999"])
def test_absurd_tool_table_diameter(ok, row):
    (ok / "t.tbl").write_text(row + " ;big\n")
    code, out = cli(ok, "ok.nc", "--check", "--tool-table", "t.tbl")
    assert one_clean_line(code, out).startswith("t.tbl:1: error: T1: ")


@pytest.mark.parametrize("stock", ["-1e300,0,0,10,10,10", "0,0,0,1e300,10,10", "-1e7,-10,-10,10,10,10",
                                   "cylinder:z:1e300:10", "cylinder:z:5:1e300", "cylinder:x:5:10:1e300,0,0"])
def test_absurd_stock(ok, stock):
    code, out = cli(ok, "ok.nc", "--check", f"--stock={stock}")
    one_clean_line(code, out, 2, "1e+06")


def _project(bounds=None, tools=None):
    return json.dumps({"tools": tools or {"1": {"shape": "cylindrical", "diameter": 6, "length": 30}},
                       "workpiece": {"automatic": False, "bounds": bounds or {"min": [-5, -5, -5], "max": [15, 5, 0]}}})


@pytest.mark.parametrize("lo,hi", [([0, 0], [1, 1]), ([-30, -25], [30, 25, 0, 5]), ([0, 0, 0, 0], [1, 1]),
                                   ([], [1, 1, 1, 1, 1, 1]), ([0, 0, 0], [1, 1, 1, 1])])
def test_camotics_bounds_of_the_wrong_length(ok, lo, hi):
    (ok / "ok.camotics.json").write_text(_project({"min": lo, "max": hi}))
    code, out = cli(ok, "ok.nc", "--check", "--no-sim")
    assert one_clean_line(code, out) == (f"ok.camotics.json: error: workpiece bounds min and max must be 3 numbers "
                                         f"each (x, y, z; mm), got min {lo!r}, max {hi!r}")


def test_camotics_bounds_absurd_or_reversed_name_the_file(ok):
    (ok / "ok.camotics.json").write_text(_project({"min": [-1e300, 0, 0], "max": [1, 1, 1]}))
    code, out = cli(ok, "ok.nc", "--check", "--no-sim")
    one_clean_line(code, out, 2, "ok.camotics.json: error: workpiece bounds: stock box coordinates must be "
                                 "within +-1e+06 mm")
    (ok / "ok.camotics.json").write_text(_project({"min": [0, 0, 0], "max": [-1, 1, 1]}))
    code, out = cli(ok, "ok.nc", "--check", "--no-sim")
    one_clean_line(code, out, 2, "ok.camotics.json: error: workpiece bounds: stock box must be")


def _stl(path, tris, header=b"binary"):
    with open(path, "wb") as f:
        f.write(header[:80].ljust(80, b" ") + struct.pack("<I", len(tris)))
        for t in tris:
            f.write(struct.pack("<3f", 0, 0, 0) + b"".join(struct.pack("<3f", *v) for v in t) + b"\0\0")


def _tetra(s=10.0, z=0.0, flip=1.0):
    a, b, c, d = (0, 0, z), (s, 0, z), (0, flip * s, z), (0, 0, z + flip * s)
    return [(a, c, b), (a, d, c), (a, b, d), (b, c, d)] if flip > 0 else [(a, b, c), (a, c, d), (a, d, b), (b, d, c)]


NAN = float("nan")
MESHES = {   # file -> (triangles or bytes, what the message says)
    "open.stl": ([((0, 0, 0), (10, 0, 0), (0, 10, 0))], "is not a closed solid (not manifold: an edge"),
    "open2.stl": (_tetra()[:3], "is not a closed solid (not manifold: an edge"),
    "nan.stl": ([((0, 0, 0), (0, 10, 0), (10, 0, NAN))] + _tetra()[1:], "not finite numbers (NaN or infinite)"),
    "inf.stl": ([((0, 0, 0), (0, 10, 0), (10, 0, float("inf")))] + _tetra()[1:], "not finite numbers"),
    "huge.stl": (_tetra(3e38), "its vertices must be within +-1e+06 mm"),
    "bowtie.stl": (_tetra() + _tetra(flip=-1.0), "is not a closed solid"),   # two solids on one vertex
    "badheader.stl": (b"solid \xff\xfe\x00\x01 junk\n" + bytes(range(256)) * 4,
                      "neither a binary STL (84 + 50 bytes a triangle"),
    "latin1.stl": (b"\xe9t\xe9 " * 100, "nor ASCII STL text (byte 0xe9 at 0)"),
    "empty.stl": (b"", "it holds no triangles"),
    "none.stl": ([], "it holds no triangles"),
    "ascii-empty.stl": (b"solid x\nendsolid x\n", "it holds no triangles"),
}


@pytest.mark.parametrize("option", ["--stock", "--design"])
@pytest.mark.parametrize("name", sorted(MESHES))
def test_bad_meshes(ok, option, name):
    data, words = MESHES[name]
    if isinstance(data, bytes):
        (ok / name).write_bytes(data)
    else:
        _stl(ok / name, data)
    code, out = cli(ok, "ok.nc", "--check", option, name)
    line = one_clean_line(code, out, 2, f"{name}: error: ", words)
    assert "charset_normalizer" not in line and "No module" not in line


def test_a_good_mesh_still_reads(ok):
    _stl(ok / "tet.stl", _tetra(40.0, z=-20.0))
    code, out = cli(ok, "ok.nc", "--check", "--no-sim", "--stock", "tet.stl")
    assert code in (0, 1) and "error: " not in out.split("findings")[0], out


def test_program_from_a_pipe(ok):
    for args in (["/dev/stdin", "--check", "--no-sim"], ["/dev/stdin", "--canon"]):
        r = command(args, ok, input=OK, capture_output=True, text=True)
        assert r.returncode == 2, r.stderr
        # (the message is the non-regular inputs' of section C: a pipe is not read, it cannot be
        # read twice)
        one_clean_line(r.returncode, r.stderr, 2, "/dev/stdin: error: Unable to open file: ")
    with open(ok / "ok.nc") as f:        # a file on stdin is a file: read as one
        r = command(["/dev/stdin", "--check", "--no-sim"], ok, stdin=f, capture_output=True, text=True)
    assert r.returncode == 0 and "/dev/stdin: OK" in r.stdout, r.stderr


# ------------------------------------------------------------------------------- 15: messages
def _program(tmp_path, text, name="p.nc"):
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return p


@pytest.mark.parametrize("line,word", [("G1 X1e300 F100", "X1e300"), ("G1 X1E3 F100", "X1E3"),
                                       ("G1 Y-1.5e-3 F100", "Y-1.5e-3"), ("G0 Z2e+2", "Z2e+2"),
                                       ("G1 X10 Y-2.5E1 F100", "Y-2.5E1")])
def test_exponent_is_not_a_3d_printer(ok, line, word):
    _program(ok, f"G21\n{line}\nM2\n")
    for args in (["p.nc", "--check", "--no-sim"], ["p.nc", "--canon"]):
        code, out = cli(ok, *args)
        if "--canon" in args:      # the motions before the error come first, as rs274 prints them
            out = out.strip().splitlines()[-1]
        msg = one_clean_line(code, out, 2, "p.nc:2: error: E word with no g code that uses it: ")
        assert "3D printer" not in msg
        assert f"{word} is " in msg and "G-code numbers have no exponent" in msg, msg


def test_a_3d_printers_gcode_is_still_named(ok):
    _program(ok, "G21\nM104 S200\nG1 X10 Y10 E1.5 F1200\n", "print.gcode")
    code, out = cli(ok, "print.gcode", "--check", "--no-sim")
    one_clean_line(code, out, 2, "print.gcode is a 3D printer's G-code")


@pytest.mark.parametrize("encoding,bom,name", [("utf-32-le", b"\xff\xfe\x00\x00", "UTF-32"),
                                               ("utf-32-be", b"\x00\x00\xfe\xff", "UTF-32"),
                                               ("utf-16-le", b"\xff\xfe", "UTF-16"),
                                               ("utf-16-be", b"\xfe\xff", "UTF-16")])
def test_utf32_is_not_called_utf16(tmp_path, encoding, bom, name):
    p = _program(tmp_path, bom + OK.encode(encoding))
    with pytest.raises(GCodeError) as e:
        gcode.interpret(p)
    assert e.value.message == f"File is {name} encoded: save the program as ASCII or UTF-8 text"
    assert e.value.line == 1


# (line 2, what we say): rs274's own message for each, checked live below where rs274 is installed
NON_ASCII = [
    ("G0 X\uff11\uff10", "bad number format (conversion failed) parsing ''"),   # fullwidth 10
    ("G0 X\u0661", "bad number format (conversion failed) parsing ''"),         # Arabic-Indic 1
    ("G\uff10 X1", "bad number format (conversion failed) parsing ''"),
    ("#1=\uff11", "bad number format (conversion failed) parsing ''"),
    ("G0 X1\uff10", "Bad character '\uff10' (U+FF10) used"),
    ("G0 X1 \u212a1", "Bad character '\u212a' (U+212A) used"),                 # the Kelvin sign, no K
    ("G0 \u00e9", "Bad character '\u00e9' (U+00E9) used"),
    ("G0 X1 \u200b", "Bad character U+200B used"),                              # invisible
    ("G0 X1 \u00a0Y1", "Bad character U+00A0 used"),
]
CONTROL = [("G0 X1\x01", "Bad character '\\001' used"), ("G0 X1\x07Y2", "Bad character '\\007' used"),
           ("G0 X1 \x1b", "Bad character '\\033' used"), ("G0 X1 \x7f", "Bad character '\\177' used"),
           ("G0 X1 \x0b Y2", "Bad character '\\013' used"), ("\x02G0 X1", "Bad character '\\002' used"),
           ("G0 X1 \\", "Bad character '\\' used"), ("G0 X1 '", "Bad character ''' used")]
# rs274 says "bad number format (trailing characters) parsing '1.2.3'" here: another class
OTHER = [("G1 X1.2.3 F100", "Bad character '.' used")]


@pytest.mark.parametrize("line,message", NON_ASCII + CONTROL + OTHER)
def test_non_ascii_and_control_characters(tmp_path, line, message):
    p = _program(tmp_path, f"G21\n{line}\nM2\n")
    with pytest.raises(GCodeError) as e:
        gcode.interpret(p)
    assert (e.value.line, e.value.message) == (2, message)
    assert all(c.isprintable() for c in e.value.message)


def test_ascii_digits_and_letters_still_read(tmp_path):
    p = _program(tmp_path, "G21\nG0 X10 y2.5 Z-.5 (caf\u00e9 \uff11\uff10)\n#1=7\nG0 X#1\nM2\n")
    m = gcode.interpret(p).motions
    m = m[np.isin(m["kind"], canon.MOTION_KINDS)]
    assert m["end"][0].tolist() == [10.0, 2.5, -0.5] and m["end"][1][0] == 7.0


@pytest.mark.skipif(RS274 is None, reason="rs274 is not installed")
@pytest.mark.parametrize("line,message", [c for c in NON_ASCII + CONTROL if c[1].isascii()])
def test_messages_match_rs274(tmp_path, line, message):
    import rs274_reference
    p = _program(tmp_path, f"G21\n{line}\nM2\n")
    ref = rs274_reference.run_rs274(p, cwd=tmp_path)
    assert not ref.ended and ref.error is not None
    if message.startswith("Bad character"):
        # rs274 names a character beyond ASCII by its first UTF-8 byte; ours is the character
        assert ref.error.startswith("Bad character '"), ref.error
        if line.isascii():
            assert ref.error == message
    else:
        assert ref.error == message


def test_toml_with_a_byte_order_mark_is_read(ok):
    (ok / "m.toml").write_bytes(b"\xef\xbb\xbf[joints]\nvelocity_mm_s = 500\n[[tools]]\nnumber = 1\n"
                                b"diameter_mm = 4\n")
    code, out = cli(ok, "machine", "--machine", "m.toml")
    assert code == 0 and "joint velocity      [500.000, 500.000, 500.000]" in out, out
    code, out = cli(ok, "ok.nc", "--check", "--no-sim", "--machine", "m.toml", "--json")
    rep = json.loads(out)
    # the machine file's tool, with what it leaves to our defaults read from the same file
    assert rep["tools"]["1"]["assumed"] == ["shape", "flute length", "holder"], rep["tools"]
    (ok / "b.toml").write_bytes(b"\xef\xbb\xbfx = = 1\n")
    code, out = cli(ok, "machine", "--machine", "b.toml")
    assert one_clean_line(code, out).startswith("b.toml:1: error: not valid TOML: Invalid value")


@pytest.mark.parametrize("table,message", [
    ("T1 P1 D6\nT1 P2 D8\n", "t.tbl:2: error: tool T1 is given twice (line 1 and line 2): give each tool once"),
    ("T01 P1 D6\n\nT1 P2 D6\n", "t.tbl:3: error: tool T1 is given twice (line 1 and line 3): give each tool once"),
    ("T1.5 P1 D6\n", "t.tbl:1: error: tool number T1.5 must be a whole number >= 0"),
    ("T2 P1 D6\nT-1 P2 D6\n", "t.tbl:2: error: tool number T-1 must be a whole number >= 0"),
    ("T1 P2.5 D6\n", "t.tbl:1: error: pocket P2.5 must be a whole number >= 0"),
    ("T1e20 P1 D6\n", "t.tbl:1: error: tool number T1e+20 must be a whole number >= 0"),
])
def test_tool_table_ambiguities(ok, table, message):
    (ok / "t.tbl").write_text(table)
    for args in (["ok.nc", "--check", "--no-sim", "--tool-table", "t.tbl"], ["ok.nc", "--canon", "--tool-table", "t.tbl"]):
        code, out = cli(ok, *args)
        assert one_clean_line(code, out) == message


@pytest.mark.parametrize("tools,message", [
    ('{"1": %s, "01": %s}', "tool '01' is tool 1 again (also given as '1'): give each tool once"),
    ('{"007": %s, "7": %s}', "tool '7' is tool 7 again (also given as '007'): give each tool once"),
    ('{"1": %s, "1": %s}', "key '1' is given twice in one object (JSON keeps the last silently; say it once)"),
    ('{" 1": %s}', "tool ' 1': a tool's key is its number (digits), e.g. \"1\""),
    ('{"1_0": %s}', "tool '1_0': a tool's key is its number (digits), e.g. \"1\""),
    ('{"-1": %s}', "tool '-1': a tool's key is its number (digits), e.g. \"1\""),
])
def test_camotics_tools_given_twice_or_misnumbered(ok, tools, message):
    t = '{"shape": "cylindrical", "diameter": 6, "length": 30}'
    (ok / "ok.camotics.json").write_text('{"tools": ' + tools.replace("%s", t) + "}")
    code, out = cli(ok, "ok.nc", "--check", "--no-sim")
    assert one_clean_line(code, out) == f"ok.camotics.json: error: {message}"


@pytest.mark.parametrize("tool,words", [
    ({"shape": "cylindrical"}, "tool 1: needs shape, diameter and length"),
    ({"shape": "cylindrical", "diameter": -1, "length": 3}, "tool 1: diameter_mm must be > 0, got -1.0"),
    ({"shape": "cylindrical", "diameter": 6, "length": 3, "units": "foo"},
     "tool 1: units must be 'metric' or 'imperial', got 'foo'"),
    ({"shape": "spiral", "diameter": 6, "length": 3}, "tool 1: unknown CAMotics shape 'spiral'"),
    ({"shape": "drill", "diameter": 6, "length": 3, "angle": "x"}, "tool 1: drill angle must be a number"),
])
def test_side_file_named_once(ok, tool, words):
    """An error in PART.camotics.json names it once, as the file of the error (not the program's,
    not twice)."""
    (ok / "ok.camotics.json").write_text(json.dumps({"tools": {"1": tool}}))
    code, out = cli(ok, "ok.nc", "--check", "--no-sim")
    line = one_clean_line(code, out, 2, f"ok.camotics.json: error: {words}")
    assert line.count("camotics.json") == 1 and "ok.nc" not in line


@pytest.mark.parametrize("extra,named", [(["--report", "r.html"], "--report"), (["--json"], "--json"),
                                         (["--json", "r.json"], "--json"), (["--stl", "p.stl"], "--stl"),
                                         (["--design", "d.stl"], "--design"), (["-o", "out"], "-o"),
                                         (["--force"], "--force"),
                                         (["--report", "r.html", "--stl", "p.stl"], "--report or --stl")])
def test_canon_with_an_output_is_refused(ok, extra, named):
    code, out = cli(ok, "ok.nc", "--canon", *extra)
    assert one_clean_line(code, out) == (f"error: --canon prints the motion stream and stops: it cannot be "
                                         f"combined with {named} (nothing else is written)")
    assert sorted(p.name for p in ok.iterdir()) == ["ok.nc"]


def test_canon_with_what_it_reads_still_runs(ok):
    (ok / "t.tbl").write_text("T1 P1 D6 Z10\n")
    code, out = cli(ok, "ok.nc", "--canon", "--tool-table", "t.tbl", "--check", "--no-sim", "--tool", "1:flat:6")
    assert code == 0 and out.rstrip().endswith("# PROGRAM_END()"), out


# --------------------------------------------------------------------- 16: G64 P, Q and naive CAM
# (G64 words, rs274's SET_MOTION_CONTROL_MODE tolerance, SET_NAIVECAM_TOLERANCE): LinuxCNC's
# convert_control_mode takes a P or Q not given or negative as none, and Q, else P, else 0
G64_CASES = [("G64", 0.0, 0.0), ("G64 P0.01", 0.01, 0.01), ("G64 P0.01 Q0.005", 0.01, 0.005),
             ("G64 Q0.005", 0.0, 0.005), ("G64 P0", 0.0, 0.0), ("G64 P0 Q0.1", 0.0, 0.1),
             ("G64 P0.02 Q0", 0.02, 0.0), ("G64 P-1", 0.0, 0.0), ("G64 P0.01 Q-1", 0.01, 0.01),
             ("G64 P-1 Q-1", 0.0, 0.0), ("G64 P-1 Q0.3", 0.0, 0.3), ("G64 P0.5 Q0.8", 0.5, 0.8)]


def _mode_lines(text):
    return [ln.lstrip("# ") for ln in text.splitlines()
            if "SET_MOTION_CONTROL_MODE(CANON_CONTINUOUS" in ln or "SET_NAIVECAM_TOLERANCE" in ln]


@pytest.mark.parametrize("words,p,q", G64_CASES, ids=[c[0] for c in G64_CASES])
def test_canon_naivecam_tolerance(ok, words, p, q):
    _program(ok, f"G21\n{words}\nG1 X1 F100\nM2\n")
    code, out = cli(ok, "p.nc", "--canon")
    assert code == 0, out
    assert _mode_lines(out)[-2:] == [f"SET_MOTION_CONTROL_MODE(CANON_CONTINUOUS, {p:.6f})",
                                     f"SET_NAIVECAM_TOLERANCE({q:.6f})"]


@pytest.mark.skipif(RS274 is None, reason="rs274 is not installed")
def test_canon_naivecam_tolerance_matches_rs274(ok):
    import rs274_reference
    text = "G21\n" + "".join(f"{w}\nG1 X{i + 1} F100\n" for i, (w, _, _) in enumerate(G64_CASES)) + "M2\n"
    p = _program(ok, text)
    ref = rs274_reference.run_rs274(p, cwd=ok)
    theirs = [ln.split("N..... ", 1)[-1] for ln in ref.text.splitlines()
              if "CANON_CONTINUOUS" in ln or "SET_NAIVECAM_TOLERANCE" in ln]
    code, out = cli(ok, "p.nc", "--canon")
    ours = _mode_lines(out)
    # rs274 prints the naive-CAM tolerance with 4 decimals, ours with 6: compare the numbers
    num = lambda s: (s.split("(")[0], float(re.findall(r"[-\d.]+", s.split(",")[-1])[-1]))  # noqa: E731
    assert [num(s) for s in ours] == [num(s) for s in theirs][:len(ours)] and len(ours) == len(theirs)


def _collinear_program(words):
    x = np.linspace(0, 10, 41)
    y = 0.001 * np.sin(x * 3)            # within 0.005 mm of the straight line
    body = "".join(f"G1 X{a:.4f} Y{b:.4f}\n" for a, b in zip(x[1:], y[1:]))
    return f"G21 G90\nG0 X0 Y0 Z0\nF600\n{words}\n{body}M2\n"


@pytest.mark.parametrize("words,merged", [("G64 P0.01", "all"), ("G64 P0.005", "all"), ("G64 P0.01 Q0.005", "all"),
                                          ("G64 P0.01 Q-1", "all"), ("G64 P0.0001", "some"),
                                          ("G64 P0.01 Q0.0001", "some"), ("G64 P0.01 Q0", "none"), ("G64", "none"),
                                          ("G64 P-1", "none"), ("G61", "none")])
def test_collinear_merge_follows_the_naivecam_tolerance(tmp_path, words, merged):
    """The planner merges a run of tiny collinear feeds into one line when LinuxCNC's naive-CAM
    detector would: under G64 P without Q too (within P), not with Q0, G64 alone or G61."""
    prog = gcode.interpret(_program(tmp_path, _collinear_program(words)))
    tp = toolpath.build(prog.motions, Machine.default())
    distinct = len(set(tp.line.tolist()))      # 40 G1 lines program them
    if merged == "all":
        assert tp.n_segments == 1, (words, tp.n_segments)
    elif merged == "some":
        assert 1 < distinct < 40, (words, distinct)
    else:
        assert distinct == 40, (words, distinct)
