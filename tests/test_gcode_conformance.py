"""Differential conformance with LinuxCNC's interpreter over the shared corpus.

Every motion (kind, end point, arc centre, rotation, feed rate or inverse-time duration) is compared
with rs274's canonical output, after placing rs274's program-frame values in our absolute mm frame
(see tests/rs274_reference.py). Cases outside this project's scope are listed explicitly and
skipped with their reason; cases in scope that we do not pass yet are strict xfails, so both the
pass count and the list of gaps are visible in the test report.
"""
from __future__ import annotations

import functools
import shlex
from pathlib import Path

import numpy as np
import pytest

from orthoglide_cam import canon
from orthoglide_cam.errors import GCodeError
from orthoglide_cam.gcode import Interpreter
from orthoglide_cam.sim.tooltable import read_tbl

from conftest import LINUXCNC_BUGS, OUT_OF_SCOPE, ROTARY_AXES
from rs274_reference import compare_motions, read_rs274, rs274_path, run_rs274

CORPUS = Path(__file__).resolve().parents[1] / ".." / "shared" / "corpus"
INTERP = CORPUS / "linuxcnc-interp"
PROGRAMS = CORPUS / "programs"
pytestmark = pytest.mark.skipif(not CORPUS.is_dir(), reason="shared corpus absent")

# rs274 run standalone reads .tbl lengths in its default machine units, inches
RS274_TBL_MM_PER_UNIT = 25.4

# OUT_OF_SCOPE, ROTARY_AXES and LINUXCNC_BUGS (test_canon_text skips them too): conftest.py
# in scope but not done: strict xfails, so a fix shows up as XPASS
NOT_DONE: dict[str, str] = {}
PROGRAM_OUT_OF_SCOPE = {
    "x-trim.ngc": "M66 wait-on-input (touchoff.ngc): no digital inputs on this machine",
    "threading.ngc": "G33 threading", "lathe_g70_71_demo.ngc": "lathe cycles G7x",
    "lathe_g7x_face_boring.ngc": "lathe cycles G7x", "lathe_g7x_quadrants.ngc": "lathe cycles G7x",
    "lathe_pawn.ngc": "lathe cycles G7x",
}
PROGRAM_NOT_DONE: dict[str, str] = {}
# the expected file holds several rs274 runs (options varied); ours is the first one
FIRST_RUN_ONLY = {"m98m99__09-disable-fanuc-subs"}
# rs274 rejects these but its expected file does not show it (FINISH from the closing '%')
EXPECTED_ERRORS = {"m98m99__04-M98-but-no-sub": "Failed to find sub 'O1' before EOF"}
# lower bounds: the in-scope pass counts must not regress (measured when written)
INTERP_PASS_BASELINE = 50
PROGRAMS_PASS_BASELINE = 55


def _interp_cases():
    rows = []
    for row in (INTERP / "cases.tsv").read_text().splitlines() if INTERP.is_dir() else []:
        name, _, args = row.partition("\t")
        rows.append((name, args))
    return rows


def _parse_args(args: str):
    try:
        a = shlex.split(args.replace("\\", ""))
    except ValueError:
        a = args.split()
    prog = tbl = ini = None
    if "-t" in a:
        tbl = a[a.index("-t") + 1]
    if "-i" in a:
        ini = a[a.index("-i") + 1]
    rest = [x for i, x in enumerate(a) if not x.startswith("-") and (i == 0 or a[i - 1] not in
                                                                       ("-t", "-i", "-v", "-n",
                                                                        "-p"))]
    if rest:
        prog = rest[-1]
    return prog, tbl, ini


def run_ours(program, tool_table=None, search_path=()):
    """Our motions up to the end or the first error (the stream yields those before an error)."""
    it = Interpreter(program, tool_table=tool_table, search_path=search_path, chunk_size=256,
                     rotary_axes=ROTARY_AXES.get(Path(program).name,
                                                 ROTARY_AXES.get(Path(program).parent.name, "")))
    out = []
    err = None
    try:
        for c in it.chunks():
            out.append(c)
    except GCodeError as e:
        err = e
    motions = np.concatenate(out) if out else canon.empty(0)
    return motions, err, it


def compare_messages(ours, theirs):
    """(MSG,...) and (DEBUG,...) texts, in order, against rs274's MESSAGE lines."""
    mine = [" ".join(m.text.split()) for m in ours if m.kind in ("MSG", "DEBUG")]
    ref = [" ".join(t.split()) for t in theirs]
    if mine == ref:
        return []
    for i, (a, b) in enumerate(zip(mine, ref)):
        if a != b:
            return [f"message {i + 1}: {a!r} vs rs274 {b!r}"]
    return [f"{len(mine)} messages, rs274 printed {len(ref)}"]


def check_against(program, expected_text, tool_table=None, search_path=(), live_args=None):
    """[] when our run agrees with rs274's, else the differences."""
    ref = read_rs274(expected_text)
    ours, err, it = run_ours(program, tool_table, search_path)
    if ref.ended:
        if err is not None:
            return [f"we rejected what rs274 ran: {err}"]
        return compare_motions(ours, ref) + compare_messages(it.messages, ref.messages)
    # rs274 stopped early (error, no M2, or an expected file from another LinuxCNC version)
    if err is None:
        no_end = any(w.text.startswith("File ended with no") for w in it.warnings)
        if live_args is not None and rs274_path():
            live = run_rs274(program, **live_args)
            if live.ended:
                return compare_motions(ours, live)
        if not no_end:
            return ["rs274 stopped early but we accepted the program"]
    return compare_motions(ours, ref, limit=len(ref.motions))


def _first_run(text):
    """The first of several runs, each introduced by a 'program: ...' header line."""
    lines = text.splitlines()
    heads = [i for i, ln in enumerate(lines) if ln.startswith("program:")]
    return "\n".join(lines[:heads[1]]) if len(heads) > 1 else text


@functools.lru_cache(maxsize=None)   # the summary test reuses the per-case runs
def _interp_result(name, args):
    d = INTERP / name
    if name in EXPECTED_ERRORS:
        prog, tbl, ini = _parse_args(args)
        err = run_ours(d / prog)[1]
        if err is None or err.message != EXPECTED_ERRORS[name]:
            return [f"expected rs274's error {EXPECTED_ERRORS[name]!r}, got {err}"]
        return []
    prog, tbl, ini = _parse_args(args)
    tools = read_tbl(d / tbl, mm_per_unit=RS274_TBL_MM_PER_UNIT) if tbl else None
    live = {"tool_table": (d / tbl) if tbl else None, "cwd": d,
            "extra_args": ["-i", ini] if ini else []}
    expected = (d / "expected").read_text()
    if name in FIRST_RUN_ONLY:
        expected = _first_run(expected)
    return check_against(d / prog, expected, tools, [d / "subs", d], live)


@pytest.mark.parametrize("name,args", _interp_cases(), ids=[c[0] for c in _interp_cases()])
def test_linuxcnc_interp_case(name, args):
    if name in OUT_OF_SCOPE:
        pytest.skip(f"out of scope: {OUT_OF_SCOPE[name]}")
    if name in NOT_DONE:
        pytest.xfail(NOT_DONE[name])
    problems = list(_interp_result(name, args))
    if name in LINUXCNC_BUGS:
        assert problems, f"{name} now agrees with rs274: drop it from LINUXCNC_BUGS"
        pytest.skip(f"known LinuxCNC defect, we differ on purpose: {LINUXCNC_BUGS[name]}")
    assert not problems, "\n".join(problems)


def _program_files():
    if not PROGRAMS.is_dir():
        return []
    return sorted(p.name for p in PROGRAMS.iterdir()
                  if p.suffix not in (".canon", ".err", ".json", ".tbl")
                  and (PROGRAMS / (p.name + ".canon")).exists())


@functools.lru_cache(maxsize=None)
def _program_result(name):
    tools = read_tbl(PROGRAMS / "tools.tbl", mm_per_unit=RS274_TBL_MM_PER_UNIT)
    return check_against(PROGRAMS / name, (PROGRAMS / (name + ".canon")).read_text(), tools,
                         [PROGRAMS])


@pytest.mark.parametrize("name", _program_files())
def test_corpus_program(name):
    if name in PROGRAM_OUT_OF_SCOPE:
        pytest.skip(f"out of scope: {PROGRAM_OUT_OF_SCOPE[name]}")
    if name in PROGRAM_NOT_DONE:
        pytest.xfail(PROGRAM_NOT_DONE[name])
    problems = _program_result(name)
    assert not problems, "\n".join(problems)


# programs rs274 rejects for their cutter compensation: LinuxCNC's message (read from rs274 runs
# with tools.tbl, whose 3.175 "inch" diameters make every entry move too short) at the line the
# .err names
COMP_REJECTIONS = {
    "comp.ngc": "Length of cutter compensation entry move is not greater than the tool radius",
    "comp311.ngc": "Length of cutter compensation entry move is not greater than the tool radius",
    "comp311_2.ngc": "Radius of cutter compensation entry arc is not greater than the tool radius",
    "gmoccapy_2_tools_with_cutter_radius_compensation.ngc":
        "Radius of cutter compensation entry arc is not greater than the tool radius",
    "lathecomp.ngc": "Length of cutter compensation entry move is not greater than the tool radius",
    "mmount.ngc": "Length of cutter compensation entry move is not greater than the tool radius",
    "useful-subroutines.ngc":
        "Length of cutter compensation entry move is not greater than the tool radius",
}


@pytest.mark.parametrize("name", sorted(COMP_REJECTIONS))
def test_corpus_comp_rejection(name):
    """rs274's error and line; what came before it agrees motion by motion (test_corpus_program)."""
    rejected = (PROGRAMS / (name + ".err")).read_text().split("rs274 rejected:", 1)[1].strip()
    tools = read_tbl(PROGRAMS / "tools.tbl", mm_per_unit=RS274_TBL_MM_PER_UNIT)
    _, err, _ = run_ours(PROGRAMS / name, tools, [PROGRAMS])
    assert err is not None and err.message == COMP_REJECTIONS[name], err
    source = Path(err.file).read_text().splitlines()[err.line - 1].strip()
    assert source == rejected


def test_pass_counts_do_not_regress():
    """Summary: in-scope pass counts per folder, with the lists printed for docs/interpreter.md."""
    interp_pass = [n for n, a in _interp_cases()
                   if n not in OUT_OF_SCOPE and n not in NOT_DONE and n not in LINUXCNC_BUGS
                   and not _interp_result(n, a)]
    progs_pass = [n for n in _program_files()
                  if n not in PROGRAM_OUT_OF_SCOPE and n not in PROGRAM_NOT_DONE
                  and not _program_result(n)]
    in_scope_interp = len(_interp_cases()) - len(OUT_OF_SCOPE)
    in_scope_progs = len(_program_files()) - len(PROGRAM_OUT_OF_SCOPE)
    print(f"\nlinuxcnc-interp: {len(interp_pass)}/{in_scope_interp} in scope pass "
          f"({len(OUT_OF_SCOPE)} out of scope, {len(NOT_DONE)} not done, "
          f"{len(LINUXCNC_BUGS)} LinuxCNC defects)")
    print(f"programs: {len(progs_pass)}/{in_scope_progs} in scope pass "
          f"({len(PROGRAM_OUT_OF_SCOPE)} out of scope, {len(PROGRAM_NOT_DONE)} not done)")
    assert len(interp_pass) >= INTERP_PASS_BASELINE
    assert len(progs_pass) >= PROGRAMS_PASS_BASELINE


# programs-more: real CAM output from other projects (UGS, cncjs, pcb2gcode), rs274 run with its
# tools.tbl; files rs274 rejects as given have a .err saying why (missing M2/% are accepted here
# with a warning and compared with the .canon of the completed copy)
MORE = CORPUS / "programs-more"
MORE_OUT_OF_SCOPE: dict[str, str] = {}
MORE_PASS_BASELINE = 57


def _more_files():
    if not MORE.is_dir():
        return []
    return sorted(p.name for p in MORE.iterdir()
                  if p.suffix not in (".canon", ".err", ".json", ".tbl")
                  and (MORE / (p.name + ".canon")).exists())


@functools.lru_cache(maxsize=None)
def _more_result(name):
    tools = read_tbl(MORE / "tools.tbl", mm_per_unit=RS274_TBL_MM_PER_UNIT)
    return check_against(MORE / name, (MORE / (name + ".canon")).read_text(), tools, [MORE])


@pytest.mark.parametrize("name", _more_files())
def test_corpus_more_program(name):
    if name in MORE_OUT_OF_SCOPE:
        pytest.skip(f"out of scope: {MORE_OUT_OF_SCOPE[name]}")
    problems = _more_result(name)
    assert not problems, "\n".join(problems)


def test_more_pass_count_does_not_regress():
    passed = [n for n in _more_files() if n not in MORE_OUT_OF_SCOPE and not _more_result(n)]
    print(f"\nprograms-more: {len(passed)}/{len(_more_files()) - len(MORE_OUT_OF_SCOPE)} in scope pass "
          f"({len(MORE_OUT_OF_SCOPE)} out of scope)")
    if _more_files():
        assert len(passed) >= MORE_PASS_BASELINE


@pytest.mark.skipif(not (PROGRAMS / "offsets.ngc").exists(), reason="offsets.ngc not in the corpus")
def test_offsets_without_a_tool_table_matches_rs274():
    """offsets.ngc selects tools by a computed number (M61 Q#<n>) and applies G43: without a tool
    table each offset is taken as 0 mm with one TOOL_OFFSET_ASSUMED warning, and the run (its
    #5403 messages included) matches rs274's, made with a table of zero lengths."""
    assert check_against(PROGRAMS / "offsets.ngc", (PROGRAMS / "offsets.ngc.canon").read_text()) == []
    _, err, it = run_ours(PROGRAMS / "offsets.ngc")
    assert err is None
    assert [(w.line, w.code) for w in it.warnings] == [(7, "TOOL_OFFSET_ASSUMED")]
