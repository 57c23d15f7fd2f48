"""The moment checks (RAPID_INTO_STOCK, SPINDLE_OFF_CUT, HOLDER_COLLISION, PLUNGE_FLAT) clear a
sweep as soon as the latest cuts around it leave no more than the contact threshold of material
in it (``timeline.Timeline.material_met``). Their findings must be those of the exhaustive check
that subtracts every overlapping earlier cut from every sweep (``Timeline.exhaustive``), text
for text, on the samples and the corpus, each program run at the command's defaults."""
from __future__ import annotations

from pathlib import Path

import pytest

from orthoglide_cam.sim import simulation, timeline
from orthoglide_cam.job import JobOptions, run_job

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT / ".." / "shared" / "corpus"
SUFFIXES = (".nc", ".ngc", ".gcode")
# left out: the corpus programs whose default run did not finish within 300 s before the early
# clearing (measured on the shared 2-core machine), or was not measured: every rapid of tort.ngc
# meets material (the exhaustive check of its crashes is the cost); tball-pocket's pocket floor
# is one plane swept thousands of times (the union is the cost)
LONG = {"tort.ngc", "cncjs__tball-pocket.gcode", "cncjs__tball-pocket-laser.gcode", "ugs__rotation.ngc",
        "cncjs__octocat.gcode", "cncjs__sample.gcode", "ugs__communicator.nc", "ugs__simple.g2.nc",
        "ugs__electric_turtle.nc", "ugs__ordbot_handle.nc"}
# in the default run: the samples and engrave.ngc; the other corpus programs whose checks find
# something (flower_mold.nc, vcarve.ngc, tiny_cat_outline.ngc, wave.gcode: 47, 26, 24 and 22 s of
# the default suite's 11-14 min) run with -m nightly
QUICK = {"engrave.ngc"}


def _programs():
    out = [pytest.param(p, id=f"samples/{p.name}", marks=pytest.mark.slow)
           for p in sorted((ROOT / "samples").glob("*.nc"))]
    for folder in ("programs", "programs-more"):
        d = CORPUS / folder
        if not d.is_dir():
            continue
        for p in sorted(d.iterdir()):
            if p.suffix not in SUFFIXES or p.name in LONG:
                continue
            mark = pytest.mark.slow if p.name in QUICK else pytest.mark.nightly
            out.append(pytest.param(p, id=f"{folder}/{p.name}", marks=mark))
    return out


def _findings(result):
    return [(f.severity, f.code, f.line, f.message) for f in result.findings]


@pytest.mark.parametrize("program", _programs())
def test_moment_findings_match_the_exhaustive_check(program, monkeypatch):
    calls = []
    simulate = simulation.simulate

    def both(*args, **kwargs):
        r = simulate(*args, **kwargs)
        monkeypatch.setattr(timeline.Timeline, "exhaustive", True)
        try:
            reference = simulate(*args, **{**kwargs, "progress": None})
        finally:
            monkeypatch.setattr(timeline.Timeline, "exhaustive", False)
        calls.append((r, reference))
        return r

    monkeypatch.setattr(simulation, "simulate", both)
    try:
        # the simulation reads the tool path and TOPP-RA's line times; the jerk-limited stream
        # is not what this compares (and its planning was most of the test's time)
        run_job(program, JobOptions(write_setpoints=False, jerk_limit=False))
    except Exception as e:          # unreadable programs (exit 2) have no simulation to compare
        if not calls:
            pytest.skip(f"no simulation: {e}")
        raise
    if not calls:
        pytest.skip("no simulation (nothing cut, or the path leaves the machine)")
    (r, reference), = calls
    assert _findings(r) == _findings(reference)
    assert r.removed_volume_mm3 == reference.removed_volume_mm3
