"""LinuxCNC 2.9's own trajectory planner as a timing peer (#25): the same programs, the same limits.

LinuxCNC runs headless on a trivkins XYZ sim machine (``bench/linuxcnc/``: per-axis and per-joint
1000 mm/s and 10000 mm/s^2, TRAJ limits ten times higher so that the axes bind, 1 ms servo
period, ``[TRAJ] ARC_BLEND_ENABLE = 1``; its planner has no jerk limit). Its "display" is
``bench/linuxcnc/display.py``, a small program on the ``linuxcnc`` Python module: ESTOP_RESET,
MACHINE_ON, home all joints, AUTO, program_open, AUTO_RUN, wait until the interpreter is idle and
motion done, exit; LinuxCNC's own script then shuts down. A realtime ``sampler`` on the servo
thread records ``motion.in-position``, ``motion.program-line``, the joint position commands and
``motion.current-vel`` every servo cycle, and ``halsampler`` copies them to a file. LinuxCNC's
planner time is the number of servo cycles during which the machine is not in position, times the
servo period. The programs' own G64 / G61 decide the blending, in LinuxCNC as in ours.

Against it: ``orthoglide-post PROG --machine cartesian --check --json -`` (the Cartesian
comparison machine, the same per-axis limits), ``motion.cycle_time_s`` with ``--no-jerk-limit``
and by default (jerk-limited); the default run's ``cycle_time_without_jerk_limit_s`` is checked
against the ``--no-jerk-limit`` run.

    python bench/bench_linuxcnc.py                       # the samples, bear.nc, scorpion.nc
    python bench/bench_linuxcnc.py --quick               # the two samples only
    python bench/bench_linuxcnc.py --feed-scale 1 10     # also every F word x 10 (a temp copy)
    python bench/bench_linuxcnc.py --programs samples/engrave.nc --json out.json

The sim runs in real time: a program takes its cycle time in wall time (bear.nc about 160 s).
Run as root, LinuxCNC runs as the unprivileged user ``--user`` (default ``lcncbench``, created
with ``useradd`` if absent) through ``runuser``; otherwise as the calling user. Without the
``linuxcnc`` command or Python module it prints "LinuxCNC not installed: skipped" and exits 0.
"""
import argparse
import concurrent.futures
import json
import os
import pwd
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = Path(__file__).resolve().parent / "linuxcnc"
CORPUS = ROOT.parent / "shared" / "corpus" / "programs"
SYSTEM_PYTHON = "/usr/bin/python3"  # the interpreter of display.py's shebang
QUICK = [ROOT / "samples" / "pocket-helical.nc", ROOT / "samples" / "engrave.nc"]
DEFAULT = QUICK + [CORPUS / "bear.nc", CORPUS / "scorpion.nc"]
LOCKFILE = Path("/tmp/linuxcnc.lock")
SERVO_PERIOD_S = 0.001  # bench.ini's [EMCMOT] SERVO_PERIOD


def linuxcnc_missing():
    """Why LinuxCNC cannot run here, or None."""
    if shutil.which("linuxcnc") is None:
        return "no linuxcnc command"
    if not Path(SYSTEM_PYTHON).exists():
        return f"no {SYSTEM_PYTHON} for the display program"
    r = subprocess.run([SYSTEM_PYTHON, "-c", "import linuxcnc"], capture_output=True)
    if r.returncode:
        return f"no linuxcnc module in {SYSTEM_PYTHON}"
    return None


def linuxcnc_version():
    for pkg in ("linuxcnc-uspace", "linuxcnc"):
        r = subprocess.run(["dpkg-query", "-W", "-f", "${Version}", pkg],
                           capture_output=True, text=True)
        if r.returncode == 0 and r.stdout.strip():
            return f"{pkg} {r.stdout.strip()}"
    return "unknown version"


def other_linuxcnc_running():
    if not LOCKFILE.exists():
        return False
    for name in ("linuxcncsvr", "milltask"):
        if subprocess.run(["pidof", "-x", name], capture_output=True).returncode == 0:
            return True
    return False  # a stale lock: LinuxCNC's script cleans it up itself


_F_WORD = re.compile(r"([Ff])(\s*)([+-]?(?:\d+\.?\d*|\.\d+))")
_COMMENT = re.compile(r"\([^)]*\)|;.*$")


def scale_feeds(text, factor):
    """Every numeric F word times factor, comments left alone; (new text, words changed, F words
    not numeric)."""
    changed = odd = 0
    out = []
    for line in text.splitlines(keepends=True):
        pieces, pos = [], 0
        for m in _COMMENT.finditer(line):
            pieces.append((line[pos:m.start()], True))
            pieces.append((m.group(0), False))
            pos = m.end()
        pieces.append((line[pos:], True))
        new = []
        for piece, is_code in pieces:
            if is_code:
                def repl(m):
                    nonlocal changed
                    changed += 1
                    return f"{m.group(1)}{float(m.group(3)) * factor:.6g}"
                piece = _F_WORD.sub(repl, piece)
                odd += len(re.findall(r"[Ff]\s*[#\[]", piece))
            new.append(piece)
        out.append("".join(new))
    return "".join(out), changed, odd


BIG_CUBE = """[machine]
name = "Cartesian PPP, 2000 mm cube (bench_linuxcnc: a program the preset's 200 mm cube refuses)"
preset = "cartesian"

[design]
cube_side_mm = 2000.0
"""


def with_g64(text, tolerance):
    """'G64 P<tolerance>' as the program's first line (after a leading '%' line)."""
    lines = text.splitlines(keepends=True)
    head = 1 if lines and lines[0].strip() == "%" else 0
    return "".join(lines[:head] + [f"G64 P{tolerance:g}\n"] + lines[head:])


def ours(program, jerk, timeout, machine="cartesian"):
    """orthoglide-post on the Cartesian machine: (motion dict, seconds, exit code)."""
    exe = Path(sys.executable).parent / "orthoglide-post"
    cmd = [str(exe) if exe.exists() else "orthoglide-post", str(program), "--machine",
           str(machine), "--check", "--json", "-"]
    if not jerk:
        cmd.append("--no-jerk-limit")
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    wall = time.perf_counter() - t0
    try:
        report = json.loads(r.stdout)
    except json.JSONDecodeError:
        raise RuntimeError(f"{' '.join(cmd)}: exit {r.returncode}: {r.stderr.strip()[-400:]}")
    return report.get("motion") or {}, wall, r.returncode


def ours_row(program, jerk, timeout, big_cube):
    """ours on the preset; if it refuses the program unplanned (it does not fit the 200 mm cube),
    again on the same machine with a 2000 mm cube (J = I: the cube does not change the timing)."""
    motion, wall, code = ours(program, jerk, timeout)
    machine = "cartesian"
    if motion.get("cycle_time_s") is None:
        motion, wall, code = ours(program, jerk, timeout, big_cube)
        machine = "cartesian, 2000 mm cube"
    return {"cycle_time_s": motion.get("cycle_time_s"), "exit": code, "wall_s": wall,
            "machine": machine,
            "cycle_time_without_jerk_limit_s": motion.get("cycle_time_without_jerk_limit_s")}


def bench_user(name):
    """The uid/gid LinuxCNC runs as: the caller's, or as root the user `name` (created if absent)."""
    if os.geteuid() != 0:
        return None
    try:
        pw = pwd.getpwnam(name)
    except KeyError:
        print(f"creating the unprivileged user {name} (useradd -m) to run LinuxCNC", flush=True)
        subprocess.run(["useradd", "-m", "-s", "/bin/bash", name], check=True)
        pw = pwd.getpwnam(name)
    return pw


def parse_samples(path):
    """Count the servo cycles of samples.txt (halsampler -t: num inpos line j0 j1 j2 vel)."""
    n = moving = overruns = gaps = 0
    first = last = None
    prev = None
    peak_vel = 0.0
    lines_seen = set()
    with open(path) as f:
        for row in f:
            parts = row.split()
            if not parts:
                continue
            if parts[0] == "overrun":
                overruns += 1
                continue
            num = int(parts[0])
            if prev is not None and num != prev + 1:
                gaps += num - prev - 1
            prev = num
            n += 1
            if parts[1] == "0":
                moving += 1
                if first is None:
                    first = num
                last = num
                peak_vel = max(peak_vel, abs(float(parts[6])))
                lines_seen.add(int(parts[2]))
    return {"samples": n, "moving_cycles": moving, "overruns": overruns, "lost_samples": gaps,
            "first_moving": first, "last_moving": last,
            "span_cycles": (last - first + 1) if first is not None else 0,
            "peak_vel_mm_s": peak_vel, "program_lines_moving": len(lines_seen)}


def run_linuxcnc(program, workdir, pw, timeout, keep, config=CONFIG):
    """One program through LinuxCNC's planner; a dict of its figures."""
    work = Path(tempfile.mkdtemp(prefix="run-", dir=workdir))
    for f in config.iterdir():
        if f.is_file():
            shutil.copy(f, work / f.name)
    prog = work / ("program" + (program.suffix or ".ngc"))
    shutil.copy(program, prog)
    ini = work / "bench.ini"
    text = ini.read_text()
    for key, value in (("@DISPLAY@", str(work / "display.py")), ("@PROGRAM@", str(prog)),
                       ("@TIMEOUT@", str(timeout))):
        text = text.replace(key, value)
    ini.write_text(text)
    (work / "display.py").chmod(0o755)
    if pw is not None:
        for p in [work, *work.iterdir()]:
            os.chown(p, pw.pw_uid, pw.pw_gid)
        cmd = ["runuser", "-u", pw.pw_name, "--", "linuxcnc", "-r", str(ini)]
    else:
        cmd = ["linuxcnc", "-r", str(ini)]
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    if pw is not None:
        env.update(HOME=pw.pw_dir, USER=pw.pw_name, LOGNAME=pw.pw_name)
    log = open(work / "linuxcnc.log", "w")
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=work, stdin=subprocess.DEVNULL, stdout=log,
                            stderr=subprocess.STDOUT, env=env, start_new_session=True)
    killed = None
    try:
        proc.wait(timeout=timeout + 90)
    except subprocess.TimeoutExpired:
        # the display did not end the run: stop it, so that LinuxCNC's script shuts down itself
        killed = "display stopped"
        pid_file = work / "display.pid"
        if pid_file.exists():
            try:
                os.kill(int(pid_file.read_text()), signal.SIGTERM)
            except (ProcessLookupError, ValueError):
                pass
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            killed = "killed"
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    finally:
        log.close()
    wall = time.perf_counter() - t0
    out = {"exit": proc.returncode, "wall_s": wall, "workdir": str(work)}
    if killed:
        out["killed"] = killed
    result = work / "result.json"
    if result.exists():
        out.update({f"display_{k}": v for k, v in json.loads(result.read_text()).items()
                    if k in ("status", "errors", "messages", "wall_s")})
    else:
        out["display_status"] = "no result"
    samples = work / "samples.txt"
    if samples.exists():
        out.update(parse_samples(samples))
        out["time_s"] = out["moving_cycles"] * SERVO_PERIOD_S
    if not keep and out.get("display_status") == "ok":
        shutil.rmtree(work, ignore_errors=True)
        out["workdir"] = None
    return out


def fmt(x, spec=".2f", unit=" s"):
    return "-" if x is None else f"{x:{spec}}{unit}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--programs", nargs="+", type=Path, help="programs (default: the two samples, "
                    "bear.nc and scorpion.nc of ../shared/corpus/programs)")
    ap.add_argument("--quick", action="store_true", help="just the two samples")
    ap.add_argument("--feed-scale", nargs="+", type=float, default=[1.0], metavar="K",
                    help="run each program with every F word x K (1 = as written; e.g. 1 10)")
    ap.add_argument("--timeout", type=float, default=900.0,
                    help="seconds per program in LinuxCNC (wall; the sim runs in real time)")
    ap.add_argument("--user", default="lcncbench", help="the unprivileged user LinuxCNC runs as "
                    "when the bench runs as root")
    ap.add_argument("--config", type=Path, default=CONFIG, help="the LinuxCNC config folder "
                    "(default bench/linuxcnc: bench.ini, bench.hal, display.py, tool.tbl)")
    ap.add_argument("--g64", type=float, metavar="P", help="put 'G64 P<P>' at the head of the "
                    "copy both planners run (a program's own G64 / G61 still overrides it): 0.01 "
                    "is ours' blend tolerance for G64 without P; LinuxCNC's own G64 without P has "
                    "no tolerance")
    ap.add_argument("--no-linuxcnc", action="store_true", help="only ours (no LinuxCNC run)")
    ap.add_argument("--keep", action="store_true", help="keep every run's folder (INI, HAL, "
                    "samples.txt, logs); failed runs are always kept")
    ap.add_argument("--json", type=Path, help="write the figures to this file too")
    args = ap.parse_args(argv)

    programs = args.programs or (QUICK if args.quick else DEFAULT)
    programs = [p if p.is_absolute() else (Path.cwd() / p) for p in programs]
    for p in programs:
        if not p.is_file():
            ap.error(f"{p}: no such program")
    missing = None if args.no_linuxcnc else linuxcnc_missing()
    if missing:
        print(f"LinuxCNC not installed: skipped ({missing})")
        return 0
    version = None if args.no_linuxcnc else linuxcnc_version()
    if not args.no_linuxcnc and other_linuxcnc_running():
        print(f"another LinuxCNC is running ({LOCKFILE} and its processes): not started")
        return 2
    pw = None if args.no_linuxcnc else bench_user(args.user)

    tmp = Path(tempfile.mkdtemp(prefix="bench-linuxcnc-"))
    os.chmod(tmp, 0o755)
    big_cube = tmp / "cartesian-2000.toml"
    big_cube.write_text(BIG_CUBE)
    jobs = []  # (label, path run)
    for k in args.feed_scale:
        for p in programs:
            if k == 1.0 and args.g64 is None:
                jobs.append((p.name, p))
                continue
            text, label, tag = p.read_text(errors="replace"), p.name, ""
            if k != 1.0:
                text, changed, odd = scale_feeds(text, k)
                note = f", {odd} F word(s) not numeric left as written" if odd else ""
                print(f"{p.name} with every F x {k:g}: {changed} F word(s) scaled{note}")
                label, tag = f"{label} F x {k:g}", f"{tag}.F{k:g}"
            if args.g64 is not None:
                text = with_g64(text, args.g64)
                label, tag = f"{label} G64 P{args.g64:g}", f"{tag}.P{args.g64:g}"
            dst = tmp / f"{p.stem}{tag}{p.suffix}"
            dst.write_text(text)
            jobs.append((label, dst))

    print(f"LinuxCNC: {version or 'not run'}; ours: orthoglide-post --machine cartesian --check",
          flush=True)
    rows = []
    # ours in a background thread (LinuxCNC's cycle count does not depend on the load)
    with concurrent.futures.ThreadPoolExecutor(max_workers=1) as pool:
        futs = {}
        for label, path in jobs:
            futs[label, "nojerk"] = pool.submit(ours_row, path, False, 3600, big_cube)
            futs[label, "jerk"] = pool.submit(ours_row, path, True, 3600, big_cube)
        for label, path in jobs:
            row = {"program": label, "path": str(path)}
            if not args.no_linuxcnc:
                print(f"  {label}: LinuxCNC running (real time) ...", flush=True)
                lc = run_linuxcnc(path, tmp, pw, args.timeout, args.keep, args.config)
                row["linuxcnc"] = lc
                status = lc.get("display_status")
                extra = "" if status == "ok" else f" [{status}: {lc.get('display_errors')}" \
                    f"{'; ' + lc['killed'] if lc.get('killed') else ''}; kept {lc['workdir']}]"
                print(f"    {fmt(lc.get('time_s'))} planner time ({lc.get('moving_cycles')} "
                      f"moving cycles, span {lc.get('span_cycles')}, lost {lc.get('lost_samples')}"
                      f", overruns {lc.get('overruns')}; peak speed "
                      f"{fmt(lc.get('peak_vel_mm_s'), '.1f', ' mm/s')}; wall "
                      f"{lc['wall_s']:.1f} s){extra}", flush=True)
            for key in ("nojerk", "jerk"):
                try:
                    row[key] = futs[label, key].result()
                except Exception as exc:  # noqa: BLE001 - a row says why
                    row[key] = {"cycle_time_s": None, "error": str(exc)}
            nj, jk = row["nojerk"], row["jerk"]
            print(f"    ours {fmt(nj['cycle_time_s'])} --no-jerk-limit, {fmt(jk['cycle_time_s'])}"
                  f" jerk-limited (the default run's no-jerk figure "
                  f"{fmt(jk.get('cycle_time_without_jerk_limit_s'), '.3f')}; exits "
                  f"{nj.get('exit')}/{jk.get('exit')}; machine {jk.get('machine')})", flush=True)
            rows.append(row)

    print()
    print("| program | LinuxCNC TP | ours, `--no-jerk-limit` | ours, default (jerk-limited) "
          "| ratio no-jerk / LinuxCNC | ratio jerk / LinuxCNC |")
    print("|---|---|---|---|---|---|")
    for row in rows:
        lc = (row.get("linuxcnc") or {})
        t = lc.get("time_s") if lc.get("display_status") == "ok" else None
        a, b = row["nojerk"]["cycle_time_s"], row["jerk"]["cycle_time_s"]
        ra = f"{a / t:.3f}" if t and a else "-"
        rb = f"{b / t:.3f}" if t and b else "-"
        cube = " (2000 mm cube)" if "2000" in (row["jerk"].get("machine") or "") else ""
        print(f"| {row['program']}{cube} | {fmt(t)} | {fmt(a)} | {fmt(b)} | {ra} | {rb} |")
    if args.json:
        args.json.write_text(json.dumps({"linuxcnc": version, "date": time.strftime("%Y-%m-%d"),
                                         "rows": rows}, indent=1))
    if not args.keep and all(r.get("linuxcnc", {}).get("workdir") is None for r in rows):
        shutil.rmtree(tmp, ignore_errors=True)
    else:
        print(f"run folders in {tmp}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
