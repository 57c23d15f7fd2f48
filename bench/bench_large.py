"""A 1-million-line CAM-style program end to end (`--check --no-sim`): time and peak memory.

    python bench/bench_large.py [LINES]

Writes the program to a temporary folder, runs `orthoglide-post PROGRAM --check --no-sim` in a
child process and reports its wall time and peak resident memory (getrusage of the child), next to
the size of the motion array (MOTION_DTYPE bytes per motion), which is what memory may grow with.
"""
import math
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from orthoglide_cam import canon


def write_program(path: Path, lines: int) -> None:
    """Raster of short G1 segments over a wavy surface, like CAM finishing output."""
    with open(path, "w") as f:
        f.write("G21 G90 G17 G64 P0.01\nT1 M6\nS12000 M3\nG0 Z10\nG0 X-40 Y-40\nG1 Z-1 F300\nF2400\n")
        n_row = 2000
        rows = (lines - 10) // n_row
        for j in range(rows):
            y = -40.0 + 80.0 * j / max(rows - 1, 1)
            for i in range(n_row):
                k = i if j % 2 == 0 else n_row - 1 - i
                x = -40.0 + 80.0 * k / (n_row - 1)
                z = -1.0 - 0.5 * math.sin(x / 7.0) * math.cos(y / 9.0)
                f.write(f"X{x:.4f} Y{y:.4f} Z{z:.4f}\n")
        f.write("G0 Z10\nM5\nM2\n")


def main(lines: int = 1_000_000):
    with tempfile.TemporaryDirectory() as d:
        prog = Path(d) / "large.nc"
        t = time.perf_counter()
        write_program(prog, lines)
        n = sum(1 for _ in open(prog))
        print(f"program: {n:,} lines, {prog.stat().st_size / 1e6:.1f} MB, written in {time.perf_counter() - t:.1f} s")
        t = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "orthoglide_cam", str(prog), "--check", "--no-sim", "-q",
                            "--json", str(Path(d) / "r.json")], capture_output=True, text=True)
        wall = time.perf_counter() - t
        peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        print(f"orthoglide-post --check --no-sim: exit {r.returncode}, {wall:.1f} s wall")
        if r.returncode not in (0, 1):
            print(r.stderr)
        import json
        rep = json.loads((Path(d) / "r.json").read_text())
        print("stages:", ", ".join(f"{k} {v:.1f} s" for k, v in rep["timings_s"].items()))
        mot = rep["motion"]["motions"]
        print(f"motions: {mot:,}; cycle time {rep['motion']['cycle_time_s']:.1f} s")
        arr_mb = mot * canon.MOTION_DTYPE.itemsize / 1e6
        print(f"peak RSS of the run: {peak_kb / 1024:.0f} MB; motion array {arr_mb:.0f} MB "
              f"({canon.MOTION_DTYPE.itemsize} B/motion)")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1_000_000)
