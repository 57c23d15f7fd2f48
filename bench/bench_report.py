"""The HTML report at scale: its size, the time the job takes to write it, and how fast it opens
in Chromium (selenium, SwiftShader WebGL): first contentful paint and the 3D view ready, for the
generated 60k-motion relief (the default run, simulated) and the 1M-line raster (`--check
--no-sim`), next to a sample's.

    python bench/bench_report.py [--motions 60000] [--lines 1000000] [--skip-large]

Figures: bench/README.md. Goals (#27): the relief's report <= 25 MB, first paint <= 3 s.
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
import bench_large  # noqa: E402
import relief_program  # noqa: E402


def job(program: Path, extra: list[str], tmp: Path) -> tuple[Path, float, dict]:
    html, rep = tmp / (program.name + ".html"), tmp / (program.name + ".json")
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "orthoglide_cam", str(program), *extra, "--report", str(html),
                        "--json", str(rep), "-o", str(tmp), "-q"], capture_output=True, text=True, cwd=str(tmp))
    wall = time.perf_counter() - t0
    if r.returncode not in (0, 1):
        raise SystemExit(r.stderr)
    return html, wall, json.loads(rep.read_text())


def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    o = webdriver.ChromeOptions()
    for a in ("--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
              "--window-size=1400,1000"):
        o.add_argument(a)
    o.binary_location = shutil.which("chromium")
    return webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=o)


def open_timed(d, html: Path) -> tuple[float, float, float]:
    """(first contentful paint, the view ready, one orbit frame) in seconds."""
    t0 = time.perf_counter()
    d.get(html.as_uri())
    while not d.execute_script("return !!(window.VIEW && window.VIEW.ready)"):
        if time.perf_counter() - t0 > 300:
            raise SystemExit("the view did not start in 300 s")
        time.sleep(0.02)
    ready = time.perf_counter() - t0
    paint = d.execute_script("const e = performance.getEntriesByName('first-contentful-paint');"
                             "return e.length ? e[0].startTime / 1000 : null")
    frame = d.execute_script("const t = performance.now(); window.VIEW.setIndex(window.VIEW.samples >> 1);"
                             "return (performance.now() - t) / 1000")
    return paint, ready, frame


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--motions", type=int, default=60000)
    ap.add_argument("--lines", type=int, default=1_000_000)
    ap.add_argument("--skip-large", action="store_true")
    a = ap.parse_args()
    d = browser()
    try:
        with tempfile.TemporaryDirectory() as t:
            tmp = Path(t)
            cases = [("sample pocket-helical.nc", ROOT / "samples" / "pocket-helical.nc", [])]
            relief = tmp / "relief.nc"
            relief.write_text(relief_program.program(relief_program.width_for(a.motions)))
            cases.append((f"relief {a.motions} motions", relief,
                          ["--stock", relief_program.stock_option(relief_program.width_for(a.motions)),
                           "--tool", relief_program.TOOL]))
            if not a.skip_large:
                large = tmp / "large.nc"
                bench_large.write_program(large, a.lines)
                cases.append((f"raster {a.lines} lines (--check --no-sim)", large, ["--check", "--no-sim"]))
            for label, prog, extra in cases:
                html, wall, rep = job(prog, extra, tmp)
                paint, ready, frame = open_timed(d, html)
                print(f"{label}: {rep['motion']['motions']} motions, report {html.stat().st_size / 1e6:.1f} MB, "
                      f"job {wall:.1f} s wall; in Chromium first paint {paint:.2f} s, view ready {ready:.2f} s, "
                      f"a slider step {1000 * frame:.1f} ms", flush=True)
    finally:
        d.quit()


if __name__ == "__main__":
    main()
