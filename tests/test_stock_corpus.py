"""The shared CAM programs with their own CAMotics tools and stock: the exact (manifold) removed
volume agrees with an independent fine height map (tests/dexel.py) within 0.5 %, the part is
watertight, and the checks say what is really there."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

from orthoglide_cam.sim import simulation, stock, tooling
from orthoglide_cam.machine import Machine

sys.path.insert(0, str(Path(__file__).resolve().parent))
import dexel  # noqa: E402

CORPUS = Path(__file__).resolve().parents[1] / ".." / "shared" / "corpus" / "programs"
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not (CORPUS / "bear.nc.canon").exists(), reason="shared corpus not present")]

# program, CAMotics project, dexel cell (mm), the findings it must give. The simulation runs at
# the defaults the CLI uses: the tool tolerance comes from the program (stock.tool_tolerance_for:
# mean cut depth / 150, 0.005..0.1 mm), so the shallow wave relief is checked as finely as it needs
CASES = [
    # vcarve.ngc never starts the spindle (no M3 in the file)
    ("vcarve.ngc", "vcarve", 0.01, {"SPINDLE_OFF_CUT"}),
    # wave.gcode starts the spindle before M6; the tool change stops it (rs274's STOP_SPINDLE_TURNING)
    # and nothing restarts it. A shallow relief (1.25 mm mean depth under a 6.25 mm ball): at a
    # fixed 0.05 mm tolerance the circumscribed tool's skin is +0.98 %; its own 0.0084 mm, +0.37 %
    ("wave.gcode", "wave", 0.05, {"SPINDLE_OFF_CUT"}),
    pytest.param("bear.nc", "bear", 0.05, set(), marks=pytest.mark.nightly),   # 29 s
    # a 1 mm flat end mill rastering down slopes steeper than the 5 deg the machine allows
    pytest.param("flower_mold.nc", "flower_mold", 0.05, {"PLUNGE_FLAT"}, marks=pytest.mark.nightly),  # 25 s
]

# the tolerance each program gets by default (mean depth / 150, clipped)
EXPECTED_TOLERANCE_MM = {"vcarve.ngc": 0.005, "wave.gcode": 0.0084, "bear.nc": 0.0899,
                         "flower_mold.nc": 0.0373}


@pytest.mark.parametrize("name,base,cell,expected", CASES,
                         ids=[(c.values if hasattr(c, "values") else c)[0] for c in CASES])
def test_corpus_removed_volume_matches_height_map(name, base, cell, expected):
    from canon_reader import read_canon
    motions = read_canon(CORPUS / f"{name}.canon").motions
    project = CORPUS / f"{base}.camotics.json"
    tools, raw = tooling.tools_from_camotics(project), stock.stock_from_camotics(project)
    r = simulation.simulate(motions, tools, raw, Machine.default())
    assert r.tool_tolerance_mm == pytest.approx(EXPECTED_TOLERANCE_MM[name], abs=1e-4)
    reference = dexel.removed_volume(motions, tools, raw.box_mm, cell)
    assert r.removed_volume_mm3 == pytest.approx(reference, rel=5e-3)
    assert r.part.status().name == "NoError" and r.to_trimesh().is_watertight
    assert r.part_volume_mm3 == pytest.approx(r.stock_volume_mm3 - r.removed_volume_mm3)
    if expected is not None:
        assert {f.code for f in r.findings} == expected
