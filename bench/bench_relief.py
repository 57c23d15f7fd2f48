"""The full default run (parse, checks, retiming, export, exact simulation, report) on generated
relief jobs (bench/relief_program.py) of growing size, and on corpus programs, with this
checkout's code and, beside it in the same run, another installed one (``--before``, e.g. main's
venv) for the ratio.

    .venv/bin/python bench/bench_relief.py [--motions 15000,30000,60000] [--before /work/venv/bin/python]
        [--corpus programs/tort.ngc,programs-more/cncjs__tball-pocket.gcode] [--timeout 3600] [--only-before]

Wall time and CPU time (this process's children: the command and its union workers) per run,
the JSON's per-stage timings and peak memory (the command's at the end of each stage, its
simulation workers') and the findings' codes, which must be the same before and after.
Figures: bench/README.md.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
import relief_program  # noqa: E402

CORPUS = ROOT / ".." / "shared" / "corpus"


def run(python: str, program: Path, extra: list[str], timeout: float, tmp: Path) -> dict:
    env = dict(os.environ)
    if python == sys.executable:
        env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    rep = tmp / f"{program.name}.{abs(hash(python))}.json"
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    try:
        # run in the temporary folder: ``python -m`` puts the working folder first on the path,
        # and from a checkout the other installation would run this checkout's code
        r = subprocess.run([python, "-m", "orthoglide_cam", str(program), *extra, "--json", str(rep),
                            "-o", str(tmp), "-q"], capture_output=True, text=True, env=env, timeout=timeout,
                           cwd=str(tmp))
        code = r.returncode
    except subprocess.TimeoutExpired:
        code = None
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    out = {"exit": code, "wall_s": wall, "cpu_s": cpu}
    if code is not None and rep.exists():
        d = json.loads(rep.read_text())
        out["timings_s"] = d.get("timings_s")
        out["peak_rss_mb"] = d.get("peak_rss_mb") or {}
        out["motions"] = (d.get("motion") or {}).get("motions")
        out["findings"] = [(f["code"], f["line"], f["message"]) for f in d["findings"]]
    return out


def show(label: str, r: dict) -> None:
    if r["exit"] is None:
        print(f"  {label:7s} did not finish within the timeout ({r['wall_s']:.0f} s wall)", flush=True)
        return
    t = r.get("timings_s") or {}
    stages = " ".join(f"{k} {v:.1f}" for k, v in t.items())
    codes = sorted({f[0] for f in r.get("findings", [])})
    print(f"  {label:7s} exit {r['exit']} wall {r['wall_s']:7.1f} s  cpu {r['cpu_s']:7.1f} s  [{stages}]  "
          f"findings {codes}", flush=True)
    # the command's peak resident memory at the end of each stage, and its simulation workers'
    peaks = r.get("peak_rss_mb") or {}
    if peaks:
        print("          peak RSS MB [" + " ".join(f"{k} {v:.0f}" for k, v in peaks.items()) + "]", flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--motions", default="15000,30000,60000")
    ap.add_argument("--before", default=None, help="python of another installation to compare with")
    ap.add_argument("--corpus", default="", help="comma-separated programs under ../shared/corpus")
    ap.add_argument("--timeout", type=float, default=3600.0)
    ap.add_argument("--only-before", action="store_true", help="run --before only (another process runs after)")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        cases = []
        for n in [int(v) for v in a.motions.split(",") if v]:
            w = relief_program.width_for(n)
            p = tmp / f"relief_{n}.nc"
            p.write_text(relief_program.program(w))
            cases.append((p, ["--stock", relief_program.stock_option(w), "--tool", relief_program.TOOL]))
        cases += [(CORPUS / c, []) for c in a.corpus.split(",") if c]
        for program, extra in cases:
            print(program.name, flush=True)
            after = run(sys.executable, program, extra, a.timeout, tmp) if not a.only_before else {}
            if after:
                show("after", after)
            if after.get("motions"):
                print(f"          {after['motions']} motions, {after['wall_s'] / after['motions'] * 1e3:.2f} ms wall "
                      f"and {after['cpu_s'] / after['motions'] * 1e3:.2f} ms CPU per motion", flush=True)
            if a.before:
                before = run(a.before, program, extra, a.timeout, tmp)
                show("before", before)
                if before["exit"] is not None and after:
                    same = before.get("findings") == after.get("findings")
                    print(f"          before / after: wall {before['wall_s'] / after['wall_s']:.2f}x, "
                          f"cpu {before['cpu_s'] / after['cpu_s']:.2f}x; findings identical: {same}", flush=True)


if __name__ == "__main__":
    main()
