"""G-code interpreter speed and memory, side by side with LinuxCNC's ``rs274 -g``.

    python bench/bench_gcode.py [--lines 500000] [--repeats 3] [--kinds corpus,cam,laser,loop]
                                [--before CHECKOUT]

Files: ``../shared/corpus/programs/flower_mold.nc`` (if present), a generated CAM-style
program (G0/G1/G2/G3 with X Y Z I J F words, the shape CAM posts write), and a fifth of it with a
comment on every motion line; a generated 180k-line laser raster with S on every line; O-word
loops (a generated 20k-iteration spiral computed with parameters, and the corpus's flowsnake.ngc);
a 30k-hole G81 drilling grid (``--kinds cycles``). For each, wall times
(best of N, fresh processes, Python start-up and imports included) of:

* ``rs274 -g FILE`` with its output to /dev/null,
* ours: ``interpret(FILE)`` (parse + canonical motion arrays),
* ours: ``interpret`` + ``canon_text.format_canon`` written to /dev/null (the ``--canon`` text),
  and the formatting alone,
* ours: the command ``orthoglide-post FILE --canon > /dev/null`` (start-up included), run
  alternately with ``rs274 -g`` so that both see the same machine load; the ratio is the median
  of the pairs' ratios, and best against best; with ``--before CHECKOUT`` (a worktree of an
  earlier commit) that checkout's command joins the alternation, so before and after are
  measured against the same rs274 runs,
* the full interpreter only (fast path off), to show what the fast path buys,

The package is byte-compiled first: an installed package has its ``.pyc`` files, and compiling
on every start (``PYTHONDONTWRITEBYTECODE`` is set in some shells) would be timed otherwise.

and the peak RSS of a streaming run (``iter_chunks``, arrays dropped) and of the ``--canon``
command at three program lengths, to show memory does not grow with the program, next to
``interpret`` holding all motion arrays.
"""
from __future__ import annotations

import argparse
import compileall
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORPUS_FILE = ROOT / ".." / "shared" / "corpus" / "programs" / "flower_mold.nc"


def write_cam_program(path: Path, n_lines: int, comments: bool = False) -> None:
    """A deterministic pocketing-like program: zig-zag feeds, rounded corners, rapids, plunges;
    with ``comments``, a comment at the end of every motion line (as some posts write)."""
    lines = ["%", "(generated CAM-style program)", "G21 G90 G17 G94", "G0 Z5.000", "M3 S12000",
             "G0 X0.000 Y0.000", "G1 Z-1.000 F300.0", "F1200.0"]
    i = 0
    x = y = 0.0
    while len(lines) < n_lines - 3:
        i += 1
        step = i % 200
        if step == 0:
            lines.append("G0 Z5.000")
            lines.append(f"G0 X{x:.3f} Y{y:.3f}")
            lines.append("G1 Z-1.000 F300.0")
            lines.append("F1200.0")
            continue
        if step % 25 == 0:
            # a quarter circle of radius 2 around a centre to the +Y side
            lines.append(f"G3 X{x - 2:.3f} Y{y + 2:.3f} I0.000 J2.000")
            x, y = x - 2, y + 2
            continue
        if step % 25 == 12:
            lines.append(f"G2 X{x + 2:.3f} Y{y + 2:.3f} I2.000 J0.000")
            x, y = x + 2, y + 2
            continue
        x = (x + 1.237) % 150.0
        y = (y + 0.013 * (i % 7)) % 100.0
        z = -1.0 - 0.001 * (i % 50)
        if i % 3 or not lines[-1].startswith(("G1", "X")):
            lines.append(f"G1 X{x:.3f} Y{y:.3f}")
        else:
            lines.append(f"X{x:.3f} Y{y:.3f} Z{z:.3f}")
    lines += ["G0 Z5.000", "M5", "M30"]
    if comments:
        lines = [ln + f" (move {i})" if ln[:1] in "GX" else ln for i, ln in enumerate(lines)]
    path.write_text("\n".join(lines) + "\n")


def write_laser_raster(path: Path, n_lines: int) -> None:
    """A laser raster as LaserGRBL / LightBurn posts write it: rows of short G1 moves along X, each
    with its own power S (the picture's grey level), G0 between rows."""
    lines = ["G21 G90 G17 G94", "M4 S0", "G0 X0 Y0", "F3000"]
    row = 0
    while len(lines) < n_lines - 2:
        y = 0.1 * row
        lines.append(f"G0 X0 Y{y:.3f}")
        for k in range(1, 400):
            level = (k * 37 + row * 11) % 1000
            lines.append(f"G1 X{0.1 * k:.3f} S{level}")
        row += 1
    lines += ["M5", "M2"]
    path.write_text("\n".join(lines[:n_lines - 2] + ["M5", "M2"]) + "\n")


def write_loop_program(path: Path, iterations: int) -> None:
    """An O-word loop that computes every point with parameters (a spiral engraved by a while
    loop, as hand-written LinuxCNC programs and some wizards do)."""
    path.write_text(f"""G21 G90 G17 G94
#<n> = {iterations}
#<i> = 0
G0 X0 Y0 Z1
G1 Z-0.2 F600
o100 while [#<i> LT #<n>]
  #<a> = [#<i> * 7.3]
  #<r> = [5 + #<i> * 0.0005]
  G1 X[#<r> * COS[#<a>]] Y[#<r> * SIN[#<a>]]
  #<i> = [#<i> + 1]
o100 endwhile
G0 Z1
M2
""")


def write_drill_program(path: Path, holes: int) -> None:
    """A drilling grid as CAM posts write it: one G81 line, then the X Y of every further hole
    (the cycle is modal), then G80."""
    lines = ["G21 G90 G17 G94", "M3 S1000", "G0 Z5", "F200", "G81 X0 Y0 Z-2 R1"]
    lines += [f"X{(i % 100) * 2.5:.3f} Y{(i // 100) * 2.5:.3f}" for i in range(1, holes)]
    path.write_text("\n".join(lines + ["G80", "M5", "M2"]) + "\n")


CHILD = r"""
import resource, sys, time, os
t0 = time.perf_counter()
mode, path = sys.argv[1], sys.argv[2]
from orthoglide_cam.gcode import interpret, iter_chunks, Interpreter
from orthoglide_cam.gcode.interpreter import program_from_chunks
t1 = time.perf_counter()
n = 0
if mode == "interpret":
    n = len(interpret(path).motions)
elif mode == "slow":
    it = Interpreter(path, fast_path=False)
    n = len(program_from_chunks(it, it.chunks()).motions)
elif mode == "stream":
    for c in iter_chunks(path):
        n += len(c)
fmt_s = 0.0
if mode == "canon":
    from orthoglide_cam.gcode.canon_text import format_canon
    prog = interpret(path)
    t2 = time.perf_counter()
    with open(os.devnull, "w") as f:
        for block in format_canon(prog):   # blocks of lines, as --canon joins them
            f.write(block)
            f.write("\n")
    fmt_s = time.perf_counter() - t2
    n = len(prog.motions)
rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(n, rss_mb, time.perf_counter() - t1, t1 - t0, fmt_s)
"""


def wall(cmd, repeats, cwd=None):
    best = None
    out = None
    for _ in range(repeats):
        t = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
        dt = time.perf_counter() - t
        if p.returncode != 0 and "rs274" not in cmd[0]:
            raise RuntimeError(p.stderr[-2000:])
        if best is None or dt < best:
            best, out = dt, p.stdout     # the figures printed by the fastest run
    return best, out


def ours(mode, path, repeats, with_format=False):
    dt, out = wall([sys.executable, "-c", CHILD, mode, str(path)], repeats, cwd=ROOT)
    n, rss, inner, imports, fmt_s = out.split()
    if with_format:
        return dt, int(n), float(rss), float(inner), float(imports), float(fmt_s)
    return dt, int(n), float(rss), float(inner), float(imports)


def console_script() -> list[str]:
    """``orthoglide-post`` as installed beside this Python, else ``python -m orthoglide_cam``."""
    script = Path(sys.executable).with_name("orthoglide-post")
    return [str(script)] if script.exists() else [sys.executable, "-m", "orthoglide_cam"]


def cli_canon_vs_rs274(path, rs274_file, repeats, before=None):
    """(ours best, rs274 best, median of per-pair ratios, and the same for ``before`` or None):
    the command itself, ``orthoglide-post FILE --canon > /dev/null``, alternating with
    ``rs274 -g`` (and with the command of the checkout ``before``, run from it)."""
    ours_cmd = console_script() + [str(path), "--canon"]
    runs = [(ours_cmd, ROOT, None, []), (["rs274", "-g", str(rs274_file)], ROOT, None, [])]
    if before is not None:
        env = dict(os.environ, PYTHONPATH=str(before))
        runs.append(([sys.executable, "-m", "orthoglide_cam", str(path), "--canon"], before, env, []))
    for _ in range(repeats):
        for cmd, cwd, env, out in runs:
            t = time.perf_counter()
            p = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=cwd,
                               env=env)
            out.append(time.perf_counter() - t)
            if p.returncode != 0 and cmd[0] != "rs274":
                raise RuntimeError(f"{cmd} failed")
    rs_t = runs[1][3]

    def against_rs274(times):
        ratios = sorted(a / b for a, b in zip(times, rs_t))
        return min(times), ratios[len(ratios) // 2]
    ours_best, ours_median = against_rs274(runs[0][3])
    before_figures = against_rs274(runs[2][3]) if before is not None else None
    return ours_best, min(rs_t), ours_median, before_figures


def command_peak_rss_mb(cmd) -> float:
    """Peak RSS of one run of ``cmd`` (its own, measured by a parent that runs nothing else)."""
    code = ("import resource, subprocess, sys; subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL);"
            " print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024)")
    out = subprocess.run([sys.executable, "-c", code, *cmd], capture_output=True, text=True, cwd=ROOT)
    return float(out.stdout)


def cli_canon(path, repeats):
    return wall(console_script() + [str(path), "--canon"], repeats, cwd=ROOT)[0]


def motion_itemsize():
    sys.path.insert(0, str(ROOT))
    from orthoglide_cam import canon
    return canon.MOTION_DTYPE.itemsize


def count_lines(path):
    with open(path, "rb") as f:
        return sum(1 for _ in f)


def bench_file(path: Path, repeats: int, slow: bool, before=None):
    n_lines = count_lines(path)
    print(f"\n{path.name}: {n_lines:,} lines")
    rs = shutil.which("rs274")
    t_rs = None
    tmp = tempfile.TemporaryDirectory()
    if rs:
        # rs274 wants M2 and no '%' lines: give it the same program in the shape it takes
        text = path.read_text().splitlines()
        body = [ln for ln in text if ln.strip() != "%"]
        if not any(ln.strip().upper() in ("M2", "M30", "M02") for ln in body[-5:]):
            body.append("M2")
        rs_file = Path(tmp.name) / path.name
        rs_file.write_text("\n".join(body) + "\n")
        t_rs, _ = wall(["sh", "-c", f"{rs} -g {rs_file} > /dev/null"], repeats)
        print(f"  rs274 -g                     {t_rs:7.3f} s  {n_lines / t_rs / 1e3:7.0f} k lines/s")
    else:
        print("  rs274 not installed: no side-by-side figure")
    rows = [("interpret (parse + motions)", "interpret"), ("interpret + format_canon", "canon")]
    if slow:
        rows.append(("full interpreter only", "slow"))
    for label, mode in rows:
        dt, n, rss, inner, imports, fmt_s = ours(mode, path, repeats, with_format=True)
        ratio = f"  {dt / t_rs:5.2f}x rs274 wall, {inner / t_rs:5.2f}x without imports" \
            if t_rs else ""
        print(f"  {label:28s} {dt:7.3f} s  {n_lines / dt / 1e3:7.0f} k lines/s  "
              f"(after imports {inner:.3f} s = {n_lines / inner / 1e3:.0f} k lines/s; imports "
              f"{imports:.2f} s; peak RSS {rss:.0f} MB){ratio}")
        if mode == "canon":
            print(f"  {'  of which format_canon':28s} {fmt_s:7.3f} s  "
                  f"{n / fmt_s / 1e3:7.0f} k motions/s")
    if t_rs:
        # the command and rs274 alternately, more pairs on short files (their times are noisier)
        pairs = max(repeats, 15 if n_lines < 100_000 else repeats)
        dt, t_rs_pair, median_ratio, before_figures = cli_canon_vs_rs274(path, rs_file, pairs,
                                                                         before)
        ratio = (f"  best {dt / t_rs_pair:4.2f}x rs274's best ({t_rs_pair:.3f} s), median of "
                 f"{pairs} alternating pairs {median_ratio:4.2f}x")
        if before_figures is not None:
            b_best, b_median = before_figures
            ratio += (f"\n  {'--before ' + Path(before).name:28s} {b_best:7.3f} s  best "
                      f"{b_best / t_rs_pair:4.2f}x rs274's best, median {b_median:4.2f}x "
                      f"(the same alternation)")
    else:
        dt, ratio = cli_canon(path, repeats), ""
    print(f"  {'orthoglide-post FILE --canon':28s} {dt:7.3f} s  {n_lines / dt / 1e3:7.0f} k lines/s  "
          f"(the command, start-up included){ratio}")
    tmp.cleanup()
    return n_lines


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--lines", type=int, default=500_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--kinds", default="corpus,cam,laser,loop",
                    help="comma-separated program kinds: corpus (flower_mold.nc), cam (the generated "
                         "CAM file, its commented fifth, and memory), laser (a 180k-line raster with S "
                         "on every line), loop (O-word loops: generated, and flowsnake.ngc), "
                         "cycles (a 30k-hole G81 grid)")
    ap.add_argument("--before", type=Path, default=None,
                    help="another checkout of the project (e.g. a git worktree of an earlier "
                         "commit): its --canon command runs in the same alternation, from it")
    args = ap.parse_args()
    kinds = set(args.kinds.split(","))
    compileall.compile_dir(str(ROOT / "orthoglide_cam"), quiet=1)
    before = args.before.resolve() if args.before else None
    if before is not None:
        compileall.compile_dir(str(before / "orthoglide_cam"), quiet=1)
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} cpus; wall times include "
          "process start and imports")
    if "corpus" in kinds and CORPUS_FILE.exists():
        bench_file(CORPUS_FILE.resolve(), args.repeats, slow=True, before=before)
    with tempfile.TemporaryDirectory() as d:
        if "laser" in kinds:
            laser = Path(d) / "laser_raster_180k.ngc"
            write_laser_raster(laser, 180_000)
            bench_file(laser, args.repeats, slow=True, before=before)
        if "loop" in kinds:
            loop = Path(d) / "loop_20k.ngc"
            write_loop_program(loop, 20_000)
            bench_file(loop, args.repeats, slow=False, before=before)
            flowsnake = CORPUS_FILE.with_name("flowsnake.ngc")
            if flowsnake.exists():
                bench_file(flowsnake.resolve(), args.repeats, slow=False, before=before)
        if "cycles" in kinds:
            drill = Path(d) / "drill_30k.ngc"
            write_drill_program(drill, 30_000)
            bench_file(drill, args.repeats, slow=False, before=before)
        if "cam" not in kinds:
            return
        big = Path(d) / f"cam_{args.lines // 1000}k.ngc"
        write_cam_program(big, args.lines)
        bench_file(big, args.repeats, slow=False, before=before)
        commented = Path(d) / f"cam_{args.lines // 5000}k_commented.ngc"
        write_cam_program(commented, args.lines // 5, comments=True)
        bench_file(commented, args.repeats, slow=True, before=before)
        # memory must not grow with program length: stream a fifth, the whole, and double
        small = Path(d) / "cam_small.ngc"
        write_cam_program(small, args.lines // 5)
        double = Path(d) / "cam_double.ngc"
        write_cam_program(double, args.lines * 2)
        _, n_s, rss_s, _, _ = ours("stream", small, 1)
        _, n_b, rss_b, _, _ = ours("stream", big, 1)
        _, n_d, rss_d, _, _ = ours("stream", double, 1)
        print(f"\npeak RSS, streaming iter_chunks: {rss_s:.0f} MB for {n_s:,} motions, "
              f"{rss_b:.0f} MB for {n_b:,}, {rss_d:.0f} MB for {n_d:,}")
        rss_cmd = [command_peak_rss_mb(console_script() + [str(p), "--canon"]) for p in (small, big, double)]
        print(f"peak RSS, orthoglide-post FILE --canon (streamed): {rss_cmd[0]:.0f} MB for "
              f"{n_s:,} motions, {rss_cmd[1]:.0f} MB for {n_b:,}, {rss_cmd[2]:.0f} MB for {n_d:,}")
        double.unlink()
        _, n_i, rss_i, _, _ = ours("interpret", big, 1)
        size = motion_itemsize()
        print(f"peak RSS, interpret() holding all {n_i:,} motions "
              f"({n_i * size / 2**20:.0f} MB of MOTION_DTYPE arrays, {size} B each): "
              f"{rss_i:.0f} MB")


if __name__ == "__main__":
    main()
