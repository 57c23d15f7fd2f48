"""What several test modules share, so that no test module imports another: plain helpers and
constants (``from conftest import ...``; pytest puts this folder on ``sys.path``).

Other helper modules: ``canon_reader`` (the reader of rs274's canonical text), ``rs274_reference``
(running rs274 and comparing its motions with ours), ``motions`` and ``table_moves`` (canon
records), ``golden``, ``dexel``, ``gcode_strategies``, ``corpus_verdicts``.
"""
from __future__ import annotations

import contextlib
import fcntl
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
from click.testing import CliRunner

from orthoglide_cam import Machine, canon
from orthoglide_cam import kinematics as K
from orthoglide_cam.machine import Tool

from motions import arc, moves
from table_moves import AXES as TABLE_AXES

ROOT = Path(__file__).resolve().parents[1]


@contextlib.contextmanager
def one_at_a_time(name: str):
    """Hold the machine-wide lock ``name`` (a lock file in the temp folder): for the programs
    whose runs share state across processes (rs274, LinuxCNC's HAL), so that ``pytest -n`` runs
    them one after the other."""
    with open(os.path.join(tempfile.gettempdir(), f"orthoglide-{name}.lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


# -- rs274 conformance: the corpus cases left out of the comparisons ---------------------------
# (test_gcode_conformance compares them with rs274's motions, test_canon_text with its text)
OUT_OF_SCOPE = {
    "compile": "C++ API build test, no program",
    # its motions and A/B/C values agree; the X/Y/Z offset parameters it prints are in the
    # standalone rs274's user units (inches), ours in the machine's (mm)
    "unit-conversion": "#5211-#5226 in rs274's inch user units (ours: mm)",
    "plug__absolute": "interpreter plug-in loading", "plug__filename": "interpreter plug-in loading",
    "plug__relative": "interpreter plug-in loading",
    "g33.1": "spindle-synchronised motion G33.1", "g76": "lathe threading cycle G76",
    "g71-endless-loop": "lathe cycles G7x", "g71-endless-loop2": "lathe cycles G7x",
    "g71-endless-loop_2": "lathe cycles G7x", "g71-with-g70": "lathe cycles G7x",
    "g72-facing": "lathe cycles G7x", "g72-missing-iteration": "lathe cycles G7x",
    "pymove": "Python remap / Python o-word", "python-self": "Python remap / Python o-word",
    "value-returned": "Python remap / Python o-word", "oword-unwind": "Python remap / INI",
    "iniparam": "INI file parameters #<_ini[...]>",
    "iniparam-failassign": "INI file parameters #<_ini[...]>",
    "g52__g92-offset-persistence": "INI/.var persistence of G92 between runs",
    "m98m99__11-main-program-oword": "shell-templated program name in cases.tsv",
}
# cases that turn rotary axes: run on an interpreter with them (rs274 has X Y Z A B C; the
# tables of machine files have AC or BC: tests/test_gcode_rotary.py runs those through --canon)
ROTARY_AXES = {"exists": "abc", "rotation__g28": "abc",
               "rotation__g53": "abc", "b-index.ngc": "bc", "ugs__rotation.ngc": "ac"}
# where rs274 is wrong and we deliberately differ
LINUXCNC_BUGS = {
    "g84__g18__g98": "rs274's G84 feeds along X/Z in G18 instead of the drilling axis Y",
    "g84__g18__g99": "rs274's G84 feeds along X/Z in G18 instead of the drilling axis Y",
    "g84__g19__g98": "rs274's G84 feeds along Y/Z in G19 instead of the drilling axis X",
    "g84__g19__g99": "rs274's G84 feeds along Y/Z in G19 instead of the drilling axis X",
}


# -- --canon against rs274 -g, motion by motion, as printed ------------------------------------
MOTION_CALLS = ("STRAIGHT_TRAVERSE", "STRAIGHT_FEED", "ARC_FEED", "STRAIGHT_PROBE", "NURBS_FEED")
_LINE = re.compile(r"^\s*(?:\d+\s+)?(?:N\S*\s+)?([A-Z_0-9]+)\((.*)\)\s*$")


def modules_a_command_imports(args, packages, timeout_s=300):
    """The modules of ``packages`` (top-level names or dotted prefixes) the command imports running
    ``args`` in a fresh interpreter (what a short job's start pays for), sorted, and what it
    printed."""
    import json
    import sys
    code = ("import io, json, sys, contextlib\n"
            "from orthoglide_cam.cli import main\n"
            "out = io.StringIO()\n"
            "with contextlib.redirect_stdout(out):\n"
            "    try:\n"
            f"        main({list(map(str, args))!r}, standalone_mode=False)\n"
            "    except SystemExit:\n"
            "        pass\n"
            f"want = {tuple(packages)!r}\n"
            "mods = sorted(m for m in sys.modules if any(m == w or m.startswith(w + '.') for w in want))\n"
            "print(json.dumps([mods, out.getvalue()]))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout_s)
    assert r.returncode == 0, r.stderr
    mods, printed = json.loads(r.stdout.strip().splitlines()[-1])
    return mods, printed


def rs274_motions(text, with_feeds=False):
    """(kinds, values in mm and deg, mm per printed unit) of rs274's motion lines, as printed
    (nine values: STRAIGHT_* x, y, z, a, b, c and three zeros; ARC_FEED its six and a, b, c);
    with ``with_feeds`` also the feed rate in force for each (mm/min, NaN for rapids; deg/min,
    unscaled, for a feed of the rotary axes alone). A NURBS_FEED's value is its number of
    control points; the chords our text adds after it (``#`` lines, which rs274 does not print)
    are not motion lines."""
    kinds, rows, units, feeds = [], [], [], []
    unit = 1.0
    rate = rate_printed = np.nan
    xyz = None            # the last motion's printed X, Y, Z (mm) and A, B, C
    for ln in text.splitlines():
        m = _LINE.match(ln.lstrip("# "))
        if not m:
            continue
        call, args = m.groups()
        if call in MOTION_CALLS and ln.lstrip().startswith("#"):
            continue
        if call == "SET_FEED_RATE":
            rate_printed = float(args)
            rate = rate_printed * unit
        elif call == "USE_LENGTH_UNITS":
            unit = 25.4 if "INCHES" in args else (10.0 if "CM" in args else 1.0)
        elif call in MOTION_CALLS:
            v = [float(x) for x in re.split(r"[,\s]+", args.strip()) if x and x != "..."]
            scale = np.full(9, unit)
            if call == "ARC_FEED":
                v = v[:9] + [0.0] * (9 - len(v[:9]))
                scale[4] = 1.0      # rotation: a count
                scale[6:] = 1.0     # angles: degrees
            elif call == "NURBS_FEED":
                v = v[:1] + [0.0] * 8
                scale[:] = 1.0      # a count of control points
            else:
                v = v[:6] + [0.0] * (9 - len(v[:6]))
                scale[3:] = 1.0
            row = np.array(v) * scale
            kinds.append(call)
            rows.append(row)
            units.append(unit)
            feed = np.nan if call == "STRAIGHT_TRAVERSE" else rate
            # the rotary axes alone (no X, Y, Z move rs274's 4 decimals show): degrees per minute
            if call in ("STRAIGHT_FEED", "STRAIGHT_PROBE") and xyz is not None and \
                    np.abs(row[:3] - xyz[0]).max() <= 1.5e-4 * max(unit, xyz[2]) and \
                    np.any(row[3:6] != xyz[1]):
                feed = rate_printed
            feeds.append(feed)
            if call != "NURBS_FEED":
                xyz = (row[:3], row[3:6], unit) if call != "ARC_FEED" else None
    out = kinds, np.array(rows).reshape(-1, 9), np.array(units)
    return out + (np.array(feeds),) if with_feeds else out


def canon_cli(program, *args):
    from orthoglide_cam.cli import main
    r = CliRunner().invoke(main, [str(program), "--canon", *map(str, args)],
                           catch_exceptions=False)
    assert r.exit_code == 0, r.output
    head = r.output.splitlines()
    assert head[[i for i, ln in enumerate(head) if not ln.startswith("#")][0]] == \
        "USE_LENGTH_UNITS(CANON_UNITS_MM)"
    return r.output


def assert_same_motions(ours_text, rs274_text, limit=None, feeds=False):
    ka, va, _, fa = rs274_motions(ours_text, with_feeds=True)
    kb, vb, ub, fb = rs274_motions(rs274_text, with_feeds=True)
    if limit is None:
        assert len(ka) == len(kb), f"{len(ka)} motions, rs274 printed {len(kb)}"
    n = min(len(ka), len(kb))
    assert n > 0
    assert ka[:n] == kb[:n]
    # 1e-4 in the units rs274 printed (its 4 decimals), mm (and 1e-4 deg for the angles)
    tol = (1e-4 + 1e-9) * np.where(np.arange(9) < 3, ub[:n, None], 1.0)
    arc = np.array([k == "ARC_FEED" for k in ka[:n]])
    tol[arc] = (1e-4 + 1e-9) * np.where(np.arange(9) < 6, ub[:n][arc][:, None], 1.0)
    bad = np.flatnonzero((np.abs(va[:n] - vb[:n]) > tol).any(axis=1))
    assert not len(bad), (f"motion {bad[0] + 1}: ours {va[bad[0]]} rs274 {vb[bad[0]]} "
                          f"({len(bad)} differ)")
    if feeds:
        # mm/min; rs274 prints 4 decimals in its units
        off = np.abs(fa[:n] - fb[:n]) > 1e-4 * ub[:n] + 1e-6 * np.abs(fb[:n])
        off &= ~(np.isnan(fa[:n]) & np.isnan(fb[:n]))
        bad = np.flatnonzero(off)
        assert not len(bad), (f"motion {bad[0] + 1}: feed {fa[bad[0]]} mm/min, rs274 "
                              f"{fb[bad[0]]}")


# -- motions -----------------------------------------------------------------------------------
def arc_corners():
    """Lines and arcs meeting at sharp corners (biarc blends), fast, near the Q2 corner (the
    default machine's cube's worst corner); lines numbered 1, 2, ..."""
    m = Machine.default()
    c0 = m.to_program(m.cube_min)[0] + 10.0
    parts, p = [], c0.copy()
    for k in range(6):
        q = p + [4.0, 0, 0]
        parts.append(moves([p, q], feed=200.0, line_step=1))
        cen = q + [1.5, 0, 0]                      # 90 degree corners into quarter circles
        end = cen + [0, 1.5 if k % 2 else -1.5, 0]
        parts.append(arc(q, end, cen, turns=-1 if k % 2 else 1, feed=200.0))
        p = end + [0, 0, 0.5]                      # then a small step up: another sharp corner
        parts.append(moves([end, p], feed=200.0, line_step=1))
    out = np.concatenate(parts)
    out["line"] = np.arange(1, len(out) + 1)
    return out


# -- stock removal: polyline motions and a fine simulation ---------------------------------------
def path_moves(points, kind=canon.FEED, rpm=10000.0, tool=1, first_line=1):
    """Motions along a polyline of tool-tip points (program frame, mm)."""
    p = np.asarray(points, float)
    m = canon.empty(len(p) - 1)
    m["kind"], m["start"], m["end"] = kind, p[:-1], p[1:]
    m["spindle_rpm"], m["tool"] = rpm, tool
    m["line"] = np.arange(len(m)) + first_line
    m["feed_mm_s"] = np.where(kind == canon.RAPID, np.nan, 10.0)
    return m


def join(*parts):
    m = np.concatenate(parts)
    m["line"] = np.arange(len(m)) + 1
    return m


BOX = [0.0, 0.0, -10.0, 60.0, 40.0, 0.0]
FLAT6 = Tool(1, "flat", 6.0, flute_length_mm=20.0)
FINE = dict(workers=1, tool_tolerance_mm=0.002, arc_tolerance_mm=0.001)


def sim(m, tool=FLAT6, box=BOX, machine=None, **kw):
    from orthoglide_cam.sim import simulation, stock
    opts = dict(FINE)
    opts.update(kw)
    st = box if isinstance(box, stock.Stock) else stock.Stock.from_box(box)
    return simulation.simulate(m, {tool.number: tool}, st, machine or Machine.default(), **opts)


# -- machines ----------------------------------------------------------------------------------
def table_machine(layout="AC", rot=(0.0, 0.0, 0.0), **table) -> Machine:
    """The Orthoglide on a rotary table of ``layout`` with the rotation point ``rot`` and the
    axes' usual ranges and rates (``table_moves.table_machine`` is the stock tests' variant: an
    A axis that turns without end, the rotation point at the cube's centre)."""
    t = {"layout": layout, "x_rot_point_mm": rot[0], "y_rot_point_mm": rot[1], "z_rot_point_mm": rot[2]}
    for ax in K.table.LAYOUTS[layout]:
        t.update(TABLE_AXES[ax])
    t.update(table)
    return Machine.from_dict({"machine": {"kinematics": "orthoglide-table"}, "table": t})


# -- LinuxCNC's HAL ----------------------------------------------------------------------------
def halrun(script: Path, tmp_path: Path, **env_vars):
    """``halrun -f script`` (then ``halrun -U``) from the checkout, ``env_vars`` added to the
    environment; the CompletedProcess of the first. One at a time: HAL is one per machine (a
    second session fails on its duplicate components, and ``halrun -U`` unloads the first's)."""
    env = dict(os.environ, **{k: str(v) for k, v in env_vars.items()})
    fifo_dir = None
    if os.geteuid() == 0:           # rtapi_app refuses root without an unprivileged fallback uid,
        # which must reach its socket: a directory of its own straight under the temp folder
        fifo_dir = tempfile.mkdtemp(prefix="orthoglide-rtapi-")
        os.chmod(fifo_dir, 0o1777)
        env.setdefault("RTAPI_UID", "65534")
        env.setdefault("RTAPI_FIFO_PATH", os.path.join(fifo_dir, "rtapi_fifo"))
    try:
        with one_at_a_time("hal"):
            r = subprocess.run(["halrun", "-f", str(script)], cwd=ROOT, env=env, capture_output=True,
                               text=True, timeout=300)
            subprocess.run(["halrun", "-U"], cwd=ROOT, env=env, capture_output=True, timeout=60)
    finally:
        if fifo_dir:
            shutil.rmtree(fifo_dir, ignore_errors=True)
    return r


def hal_play_and_sample(stream: Path, n: int, tmp_path: Path, *, stream_pins: int, sampled: int,
                        nets, ddt: int = 0, period_ns: int = 1000000) -> np.ndarray:
    """Play the ``n`` samples of the setpoint file ``stream`` with halstreamer into
    ``streamer cfg=f...`` (``stream_pins`` pins) on a servo thread of ``period_ns``, through
    ``ddt`` ddt components if any, and record ``sampled`` float pins with sampler/halsampler;
    ``nets`` are the HAL ``net`` lines wiring them. The (n, sampled) array halsampler printed."""
    out = tmp_path / "sampled.txt"
    script = tmp_path / "play.hal"
    script.write_text("\n".join([
        f"loadrt threads name1=servo period1={period_ns}",
        f"loadrt streamer depth={n + 16} cfg={'f' * stream_pins}",
        *([f"loadrt ddt count={ddt}"] if ddt else []),
        f"loadrt sampler depth={n + 16} cfg={'f' * sampled}",
        "addf streamer.0 servo",
        *[f"addf ddt.{k} servo" for k in range(ddt)],
        "addf sampler.0 servo",
        *nets,
        # the whole stream is in the FIFO before the thread starts: no underrun on a busy machine
        f"loadusr -w halstreamer -c 0 {stream}",
        "start",
        f"loadusr -w halsampler -c 0 -n {n} {out}",
        "stop",
    ]) + "\n")
    r = halrun(script, tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    return np.loadtxt(out, ndmin=2)[:, -sampled:]      # halsampler may print a sample number first


def invoke_in(cwd, *args):
    """The command in-process, ``cwd`` (None: as it is) the working folder: click's ``Result``."""
    from click.testing import CliRunner
    from orthoglide_cam.cli import main
    old = os.getcwd()
    if cwd:
        os.chdir(cwd)
    try:
        return CliRunner().invoke(main, [str(a) for a in args])
    finally:
        os.chdir(old)


def wait_until(pred, timeout_s: float, poll_s: float = 0.05) -> bool:
    """Poll ``pred`` until it holds (True) or ``timeout_s`` passes (False)."""
    import time
    t0 = time.time()
    while time.time() - t0 < timeout_s:
        if pred():
            return True
        time.sleep(poll_s)
    return False
