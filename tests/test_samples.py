"""The shipped samples do what samples/README.md says: exit code and finding codes per program."""
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "samples"


def expected_table():
    rows = {}
    for line in (SAMPLES / "README.md").read_text().splitlines():
        m = re.match(r"\|\s*`([\w-]+\.nc)`\s*\|[^|]*\|\s*(\d)\s*\|\s*([^|]*)\|\s*(\w+)[^|]*\|", line)
        if m:
            codes = set() if m.group(3).strip() == "none" else {c.strip() for c in m.group(3).split(",")}
            rows[m.group(1)] = (int(m.group(2)), codes, m.group(4) == "written")
    return rows


def test_readme_lists_every_sample():
    assert set(expected_table()) == {p.name for p in SAMPLES.glob("*.nc")}


@pytest.mark.slow
def test_samples_as_readme_says(tmp_path):
    table = expected_table()
    parts = [str(SAMPLES / n) for n in sorted(table)]
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "orthoglide_cam", *parts, "--json", "-o", str(out)],
                       capture_output=True, text=True, cwd=tmp_path, timeout=900)
    reports = json.loads(r.stdout)
    assert r.returncode == max(code for code, _, _ in table.values())
    assert len(reports) == len(parts)
    for rep in reports:
        name = Path(rep["program"]).name
        code, codes, written = table[name]
        assert rep["ok"] == (code == 0), rep["program"]
        assert {f["code"] for f in rep["findings"]} == codes, rep["program"]
        # nothing unsafe is left ready to stream: a setpoint file for the programs judged OK only
        assert (out / (name + ".setpoints.csv")).exists() == written == rep["ok"], name
        assert ("setpoints" in rep["outputs"]) == written, name
        for f in rep["findings"]:
            if f["code"] not in ("STOCK_OUTSIDE_CUBE", "NOT_PLANNED", "PLACEMENT_ADVICE", "SETPOINTS_WITHHELD",
                                 "STREAM_WITHIN_LIMITS", "JERK_LIMIT_NOT_APPLIED"):
                assert isinstance(f["line"], int) and f["line"] > 0, f
