"""Program files as a whole: how they may end (a lone trailing '%'), what counts as no program,
line ends, and the bounds that stop any input (line length, expression depth, lines executed).
Bounds are tested with small limits so the tests run fast."""
from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from orthoglide_cam import canon
from orthoglide_cam.errors import GCodeError
from orthoglide_cam.gcode import Interpreter, interpret, source
from orthoglide_cam.gcode.interpreter import program_from_chunks
from orthoglide_cam.gcode.read import MAX_EXPRESSION_DEPTH

from conftest import assert_same_motions, canon_cli
from rs274_reference import run_locked

RS274 = shutil.which("rs274")

# a post that ends its files with '%' and never opens one
TRAILING_PERCENT = """(post: trailing percent)
G21 G90 G17
G0 Z5
G0 X10 Y10
M3 S10000
G1 Z-1 F300
G1 X40 Y10 F900
G2 X40 Y30 I0 J10
G1 X10 Y30
G0 Z5
%
"""


def _run(path, fast=True, **kw):
    it = Interpreter(path, fast_path=fast, fast_min_run=1, **kw)
    return program_from_chunks(it, it.chunks())


def _reject(path, **kw) -> GCodeError:
    for fast in (True, False):
        with pytest.raises(GCodeError) as ei:
            _run(path, fast=fast, **kw)
        if fast:
            first = ei.value
        else:
            # both paths refuse the same line with the same words
            assert (ei.value.line, ei.value.message) == (first.line, first.message)
    assert first.file == str(path)
    return first


# -- a lone '%' at the end ---------------------------------------------------------------------
def test_trailing_percent_ends_the_program_with_a_warning(tmp_path):
    p = tmp_path / "trail.nc"
    p.write_text(TRAILING_PERCENT + "\n\n")          # blank lines after it are nothing
    prog = interpret(p)
    assert len(prog.moves) == 7
    w = [x for x in prog.warnings if "'%'" in x.text]
    assert len(w) == 1 and w[0].line == 11 and "program ends there" in w[0].text


@pytest.mark.skipif(RS274 is None, reason="rs274 not installed")
def test_trailing_percent_canon_is_rs274s_motions_for_the_file_without_it(tmp_path):
    p = tmp_path / "trail.nc"
    p.write_text(TRAILING_PERCENT)
    copy = tmp_path / "copy.nc"
    copy.write_text(TRAILING_PERCENT.replace("%\n", ""))
    ref = run_locked([RS274, "-g", str(copy)], capture_output=True, text=True, timeout=60,
                     stdin=subprocess.DEVNULL, cwd=tmp_path).stdout
    ours = canon_cli(p)
    assert "warning: Program ends with a '%' line" in ours
    assert_same_motions(ours, ref, feeds=True)


def test_percent_with_code_after_it_is_still_an_error(tmp_path):
    p = tmp_path / "mid.nc"
    p.write_text("G21\nG0 X1\n%\nG0 X2\n")
    e = _reject(p)
    assert e.line == 3 and "middle of the program" in e.message


# -- nothing to run ----------------------------------------------------------------------------
@pytest.mark.parametrize("text,only_comments", [
    ("", False), ("\n  \n\t\n", False), ("(only a comment)\n", True),
    ("; a note\n(another)\n\n(MSG, hello)\n", True), ("%\n(title)\n%\n", True), ("%\n%\n", False),
])
def test_blank_and_comments_only_files_are_both_no_program(tmp_path, text, only_comments):
    """rs274 refuses both; a machinist handed either has the wrong file or a failed export."""
    p = tmp_path / "nothing.nc"
    p.write_text(text)
    e = _reject(p)
    assert e.line == 1 and e.message.startswith("Empty program: the file holds no G-code")
    assert e.message.endswith("(only comments)") == only_comments


def test_a_program_of_one_code_is_a_program(tmp_path):
    p = tmp_path / "m2.nc"
    p.write_text("(header)\nM2\n")
    assert len(interpret(p).moves) == 0


# -- line ends ---------------------------------------------------------------------------------
def test_cr_only_line_ends_are_named(tmp_path):
    p = tmp_path / "mac.nc"
    p.write_bytes(b"G21 G90\rG0 X1 Y1\rG1 X5 F100\rM2\r")
    e = _reject(p)
    assert e.line == 1 and "CR only" in e.message and "Multiple" not in e.message


def test_cr_only_file_longer_than_a_line_may_be_is_named_too(tmp_path, monkeypatch):
    monkeypatch.setattr(source, "MAX_LINE_BYTES", 200)
    p = tmp_path / "mac.nc"
    p.write_bytes(b"G21 G90\r" + b"G1 X1 F100\r" * 50)
    e = _reject(p)
    assert e.line == 1 and "carriage return (CR) only" in e.message


def test_cr_inside_a_run_of_plain_lines(tmp_path):
    """A CR inside one line of a long run of fast-path lines: the same error on both paths."""
    lines = ["G21 G90 F600"] + [f"G1 X{i} Y1" for i in range(40)]
    p = tmp_path / "mixed.nc"
    p.write_bytes(("\n".join(lines[:20]) + "\nG1 X5\rY7\n" + "\n".join(lines[20:]) + "\nM2\n")
                  .encode())
    e = _reject(p)
    assert e.line == 21 and "CR only" in e.message


def test_crlf_files_are_fine(tmp_path):
    p = tmp_path / "dos.nc"
    p.write_bytes(b"G21 G90\r\nG0 X1 Y1\r\nG1 X5 F100\r\nM2\r\n")
    assert len(interpret(p).moves) == 2


# -- line length -------------------------------------------------------------------------------
def test_line_too_long_is_refused_at_its_line_after_the_lines_before_it(tmp_path, monkeypatch):
    monkeypatch.setattr(source, "MAX_LINE_BYTES", 100)
    monkeypatch.setattr(source, "READ_AHEAD_BYTES", 64)     # the long line spans read blocks
    p = tmp_path / "long.nc"
    p.write_bytes(b"G21 G90\nG0 X1\nG0 X2\n(" + b"x" * 300 + b")\nG0 X3\nM2\n")
    e = _reject(p)
    assert e.line == 4 and "Line longer than 100 bytes" in e.message
    # what ran before it came out first (streamed), as for any error
    it = Interpreter(p)
    got = []
    with pytest.raises(GCodeError):
        for chunk in it.chunks():
            got.append(chunk)
    moves = np.concatenate(got)
    assert list(moves["end"][:, 0][moves["kind"] == canon.RAPID]) == [1.0, 2.0]


def test_a_line_at_the_limit_is_read(tmp_path, monkeypatch):
    monkeypatch.setattr(source, "MAX_LINE_BYTES", 100)
    p = tmp_path / "edge.nc"
    line = b"G0 X1 (" + b"y" * (100 - 9) + b")\n"
    assert len(line) == 100
    p.write_bytes(b"G21\n" + line + b"M2\n")
    assert len(interpret(p).moves) == 1


def test_dev_zero_stops(tmp_path):
    """An endless device is no program: refused from its stat, never read (issue #29 item 11); a
    file of NUL bytes stops at its first line."""
    with pytest.raises(GCodeError) as ei:
        interpret("/dev/zero")
    assert "it is a character device, not a regular file" in ei.value.message
    p = tmp_path / "zeros.nc"
    p.write_bytes(bytes(1 << 20))
    with pytest.raises(GCodeError) as ei:
        interpret(p)
    assert "NUL byte" in ei.value.message and ei.value.line == 1


def test_endless_line_without_nul_stops(tmp_path, monkeypatch):
    monkeypatch.setattr(source, "MAX_LINE_BYTES", 1000)
    p = tmp_path / "spaces.nc"
    p.write_bytes(b"G0 X1" + b" " * 100_000)           # no newline at all
    e = _reject(p)
    assert e.line == 1 and "Line longer than 1000 bytes" in e.message


# -- expression depth --------------------------------------------------------------------------
def test_expression_nesting_is_bounded(tmp_path):
    ok = tmp_path / "ok.nc"
    d = MAX_EXPRESSION_DEPTH
    ok.write_text(f"G21\nG0 X{'[' * d}1{']' * d}\nM2\n")
    assert interpret(ok).moves["end"][0][0] == 1.0
    for text in (f"G0 X{'[' * 500}1{']' * 500}", f"G0 X{'#' * 500}1", f"#1 = {'abs[' * 500}1{']' * 500}",
                 f"G0 X{'[' * (d + 1)}1{']' * (d + 1)}"):
        bad = tmp_path / "deep.nc"
        bad.write_text(f"G21\n{text}\nM2\n")
        e = _reject(bad)
        assert e.line == 2 and f"more than {d} levels" in e.message


# -- lines executed ----------------------------------------------------------------------------
def test_nested_loops_are_bounded_by_lines_executed(tmp_path):
    """Each loop stays under max_loop_iterations, but together they would run ~1e9 lines."""
    p = tmp_path / "runaway.nc"
    p.write_text("G21\no1 while [1]\no2 repeat [999]\nG0 X1\no2 endrepeat\no1 endwhile\nM2\n")
    e = _reject(p, max_lines=5000)
    assert "more than 5000 lines" in e.message and 2 <= e.line <= 6


def test_calls_multiplying_lines_are_bounded(tmp_path):
    """No loop at all: each subroutine calls the next ten times (10^6 lines from 40)."""
    subs = []
    for k in range(1, 6):
        body = "\n".join([f"o{k + 1} call"] * 10) if k < 5 else "G0 X1"
        subs.append(f"o{k} sub\n{body}\no{k} endsub")
    p = tmp_path / "calls.nc"
    p.write_text("\n".join(subs) + "\nG21\no1 call\nM2\n")
    e = _reject(p, max_lines=3000)
    assert "more than 3000 lines" in e.message


def test_plain_lines_count_too(tmp_path):
    p = tmp_path / "long.nc"
    p.write_text("G21 G90 F600\n" + "".join(f"G1 X{i % 7} Y{i % 5}\n" for i in range(200)) + "M2\n")
    assert len(interpret(p, max_lines=202).moves) == 200
    e = _reject(p, max_lines=150)
    assert "more than 150 lines" in e.message
