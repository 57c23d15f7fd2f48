"""The install CI uses is reproducible: constraints.txt pins every dependency pyproject.toml
names (with its extras), so the recorded outputs are checked against known versions; a nightly
run checks them under the newest versions a user's install would take."""
from __future__ import annotations

import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _name(requirement: str) -> str:
    return re.split(r"[<>=!~\[; ]", requirement.strip(), maxsplit=1)[0].lower().replace("_", "-")


def _pins() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            assert version, f"constraints.txt: {line!r} is not pinned with =="
            pins[name.lower().replace("_", "-")] = version
    return pins


def test_every_dependency_is_pinned_for_ci():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    wanted = [*project["dependencies"], *project["optional-dependencies"]["test"]]
    pins = _pins()
    assert not [r for r in wanted if _name(r) not in pins], "add them to constraints.txt"
    # the pins satisfy the ranges users install from (the lower bounds pyproject states)
    for r in wanted:
        m = re.search(r">=\s*([\d.]+)", r)
        if m:
            have = tuple(int(x) for x in re.findall(r"\d+", pins[_name(r)])[:3])
            need = tuple(int(x) for x in m.group(1).split("."))
            assert have[:len(need)] >= need, (r, pins[_name(r)])


@pytest.mark.nightly
def test_recorded_outputs_hold_under_the_newest_versions(tmp_path):
    """A fresh environment with the newest versions pyproject's ranges allow (no constraints):
    the samples' recorded outputs hold there too."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    pip = [str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "--upgrade"]
    subprocess.run([*pip, "-e", f"{ROOT}[test]"], check=True, timeout=1800)
    r = subprocess.run([str(venv / "bin" / "python"), "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        str(ROOT / "tests" / "test_golden.py"), "-k", "samples"],
                       cwd=ROOT, capture_output=True, text=True, timeout=3000,
                       env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
