"""Property tests on random G-code (tests/gcode_strategies.py).

* valid programs: we accept them, the fast path and the full interpreter agree record for
  record, and (when rs274 is installed) our motions equal rs274's, motion by motion;
* corrupted programs: the only outcomes are a Program or a GCodeError naming the file and a line
  inside it; nothing else escapes.

A bounded number of examples runs by default; ``-m nightly`` runs many more.
"""
from __future__ import annotations

import os
import tempfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from orthoglide_cam import canon
from orthoglide_cam.gcode.canon_text import format_canon
from orthoglide_cam.errors import GCodeError
from orthoglide_cam.gcode import Interpreter, interpret
from orthoglide_cam.gcode.interpreter import program_from_chunks

from conftest import assert_same_motions
from gcode_strategies import (compensated_contours, corrupted_programs, spline_programs,
                              valid_programs)
from motions import assert_same_records
from rs274_reference import compare_motions, rs274_path, run_rs274

QUICK = settings(max_examples=40, deadline=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
NIGHTLY = settings(max_examples=2000, deadline=None,
                   suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
needs_rs274 = pytest.mark.skipif(rs274_path() is None, reason="rs274 (linuxcnc-uspace) absent")


def _write(data, suffix=".ngc"):
    fd, path = tempfile.mkstemp(suffix=suffix, prefix="fuzz_")
    with os.fdopen(fd, "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())
    return path


def _run(path, fast=True, rotary=""):
    # fast_min_run=1 so that short runs of plain lines take the fast path too
    it = Interpreter(path, fast_path=fast, max_loop_iterations=2000, fast_min_run=1,
                     rotary_axes=rotary)
    return program_from_chunks(it, it.chunks())


def _check_valid(text, rotary=""):
    path = _write(text)
    try:
        prog = _run(path, rotary=rotary)
        full = _run(path, fast=False, rotary=rotary)
        assert len(prog.motions) == len(full.motions)
        for name in canon.MOTION_DTYPE.names:
            a, b = prog.motions[name], full.motions[name]
            if a.dtype.kind == "f":
                np.testing.assert_allclose(a, b, atol=1e-9, rtol=0, err_msg=name)
            else:
                np.testing.assert_array_equal(a, b, err_msg=name)
        assert prog.motions["kind"][-1] == canon.END
        return path, prog
    except BaseException:
        os.unlink(path)
        raise


def _check_against_rs274(text, rotary=""):
    path, prog = _check_valid(text, rotary)
    try:
        ref = run_rs274(path)
        assert ref.ended, f"rs274 rejected a generated program: {ref.error}\n{text}"
        problems = compare_motions(prog.motions, ref)
        assert not problems, "\n".join(problems) + "\n" + text
        # the messages too: the probe blocks print rs274's simulated result and rest point
        mine = [" ".join(m.text.split()) for m in prog.messages if m.kind in ("MSG", "DEBUG")]
        assert mine == [" ".join(m.split()) for m in ref.messages], text
        # and --canon's text in rs274's own frame, number by number
        assert_same_motions("\n".join(format_canon(prog)), ref.text)
    finally:
        os.unlink(path)


def _check_corrupted(data):
    path = _write(data)
    try:
        n_lines = data.count(b"\n") + 1
        try:
            prog = interpret(path, max_loop_iterations=2000)
        except GCodeError as e:
            assert e.file == path
            assert e.line is None or 1 <= e.line <= n_lines, (e, n_lines)
            assert e.message and "\n" not in e.message
            return
        assert isinstance(prog, canon.Program)
        mv = prog.moves
        assert np.all(np.isfinite(mv["end"]))
        assert np.all((mv["line"] >= 1) & (mv["line"] <= n_lines))
    finally:
        os.unlink(path)


@QUICK
@given(valid_programs())
def test_valid_programs_run_and_both_paths_agree(text):
    path, _ = _check_valid(text)
    os.unlink(path)


@needs_rs274
@QUICK
@given(valid_programs())
def test_valid_programs_match_rs274(text):
    _check_against_rs274(text)


@QUICK
@given(corrupted_programs())
def test_corrupted_programs_give_program_or_gcode_error(data):
    _check_corrupted(data)


def _outcome(path, fast):
    try:
        return _run(path, fast)
    except GCodeError as e:
        return str(e)


def _check_paths_agree(data):
    path = _write(data)
    try:
        a, b = _outcome(path, True), _outcome(path, False)
        if isinstance(a, str) or isinstance(b, str):
            assert a == b
            return
        assert_same_records(a.motions, b.motions)
        assert a.messages == b.messages and a.warnings == b.warnings
    finally:
        os.unlink(path)


@QUICK
@given(corrupted_programs())
def test_corrupted_programs_same_outcome_on_both_paths(data):
    _check_paths_agree(data)


# Lines made only of the bytes plain lines are made of, valid or not (signs, points and words in
# every order), with comments plain and special: the fast path must take exactly those the full
# interpreter executes the same way, and leave the others to it (same error, same line).
_PLAIN_WORD = st.builds(lambda letter, body: letter + body, st.sampled_from(list("GXYZIJKFNSgxsM \t")),
                        st.text(alphabet="0123456789.+- \r", max_size=8))
_COMMENT_PIECE = st.sampled_from(["(c)", "( msg,hi)", "(MSG,x)", "(debug,#1)", "(print,a)",
                                  "(abort,no)", "(a;b)", ";x", "; (msg,y)", "(a(b)c)", "(", ")",
                                  "(\u00e4)", "(Message)", "(open", ";"])
_PLAIN_ALPHABET_LINE = st.lists(st.one_of(_PLAIN_WORD, _PLAIN_WORD, _PLAIN_WORD, _COMMENT_PIECE),
                                min_size=0, max_size=5).map("".join)


@st.composite
def plain_alphabet_programs(draw) -> bytes:
    body = draw(st.lists(_PLAIN_ALPHABET_LINE, min_size=1, max_size=30))
    return ("G21 G90 G17 F600\n" + "\n".join(body) + "\nM2\n").encode()


@QUICK
@given(plain_alphabet_programs())
def test_plain_alphabet_lines_same_outcome_on_both_paths(data):
    _check_paths_agree(data)


@pytest.mark.nightly
@NIGHTLY
@given(plain_alphabet_programs())
def test_plain_alphabet_lines_nightly(data):
    _check_paths_agree(data)


@pytest.mark.nightly
@needs_rs274
@NIGHTLY
@given(valid_programs(max_blocks=60))
def test_valid_programs_match_rs274_nightly(text):
    _check_against_rs274(text)


@pytest.mark.nightly
@NIGHTLY
@given(corrupted_programs())
def test_corrupted_programs_nightly(data):
    _check_corrupted(data)


# On a table machine (AC or BC): the same programs with A/B/C words in moves, arcs, probes,
# G28/G30 and offsets, and blocks turning the rotary axes alone (gcode_strategies, ``rotary``)
@needs_rs274
@settings(QUICK, max_examples=25)
@given(st.sampled_from(["ac", "bc"]).flatmap(lambda r: st.tuples(st.just(r),
                                                                 valid_programs(rotary=r))))
def test_valid_programs_with_rotary_axes_match_rs274(case):
    rotary, text = case
    _check_against_rs274(text, rotary)


@pytest.mark.nightly
@needs_rs274
@NIGHTLY
@given(st.sampled_from(["ac", "bc", "a"]).flatmap(
    lambda r: st.tuples(st.just(r), valid_programs(max_blocks=60, rotary=r))))
def test_valid_programs_with_rotary_axes_match_rs274_nightly(case):
    rotary, text = case
    _check_against_rs274(text, rotary)


def _ours_and_rs274(path, where):
    """Our motions and error (or None), and rs274's run of the same file."""
    motions, err = [], None
    try:
        for c in Interpreter(path).chunks():
            motions.append(c)
    except GCodeError as e:
        err = e
    mine = np.concatenate(motions) if motions else canon.empty(0)
    for _ in range(3):
        # under load rs274 now and then prints nothing at all (never reproduced alone): again
        ref = run_rs274(path, cwd=where)
        if ref.ended or ref.error != "rs274 stopped":
            break
    return mine, err, ref


def _same_run_as_rs274(text, name):
    """``text`` run by us and by rs274 (in a directory of its own: rs274 reads and writes its
    parameter file where it runs): the same outcome, or the same error at the same line; the same
    motions before it (none that the compensation's look-ahead still held; each spline one
    NURBS_FEED at its place); and ``--canon`` printing them as rs274 does."""
    with tempfile.TemporaryDirectory(prefix=f"fuzz_{name}_") as where:
        path = os.path.join(where, f"{name}.ngc")
        with open(path, "w") as f:
            f.write(text)
        mine, err, ref = _ours_and_rs274(path, where)
    if ref.ended:
        assert err is None, f"we rejected what rs274 ran: {err}\n{text}"
    else:
        assert err is not None, f"rs274 rejected it ({ref.error}), we did not\n{text}"
        assert err.message == ref.error, f"{err} vs rs274 {ref.error}\n{text}"
        # rs274 prints the offending line after its message
        source = text.splitlines()[err.line - 1].strip()
        assert source == ref.error_source, f"{err}: our line {source!r}, rs274's " \
            f"{ref.error_source!r}\n{text}"
    problems = compare_motions(mine, ref)
    assert not problems, "\n".join(problems) + "\n" + text
    if np.isin(mine["kind"], canon.MOTION_KINDS).any():
        assert_same_motions("\n".join(format_canon(canon.Program(motions=mine))), ref.text)


# Cutter radius compensation against rs274: the compensated path motion by motion, or, when
# LinuxCNC rejects the contour (an inside corner the tool cannot reach), the same error at the
# same line after the same motions.
def _check_comp_against_rs274(text):
    _same_run_as_rs274(text, "comp")


COMP_QUICK = settings(QUICK, max_examples=25)


@needs_rs274
@COMP_QUICK
@given(compensated_contours())
def test_compensated_contours_match_rs274(text):
    _check_comp_against_rs274(text)


@pytest.mark.nightly
@needs_rs274
@NIGHTLY
@given(compensated_contours())
def test_compensated_contours_match_rs274_nightly(text):
    _check_comp_against_rs274(text)


# Splines against rs274, which prints NURBS_FEED(points, ...) without the curve: the same
# outcome (or error, line and message), every other motion the same, each spline of ours where
# rs274 has its NURBS_FEED with the same number of control points (compare_motions; the curve
# itself: test_gcode -k spline)
def _check_splines_against_rs274(text):
    _same_run_as_rs274(text, "spline")


@needs_rs274
@settings(QUICK, max_examples=25)
@given(spline_programs())
def test_spline_programs_match_rs274(text):
    _check_splines_against_rs274(text)


@pytest.mark.nightly
@needs_rs274
@NIGHTLY
@given(spline_programs())
def test_spline_programs_match_rs274_nightly(text):
    _check_splines_against_rs274(text)
