"""``--origin best``: program zero where the machine is best conditioned along the path."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from orthoglide_cam.checks import placement, reach
from orthoglide_cam.job import JobOptions, run_job
from orthoglide_cam.machine import Machine

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT / ".." / "shared" / "corpus" / "programs"
PROGRAMS = [ROOT / "samples" / n for n in ("pocket-helical.nc", "drill-canned.nc", "engrave.nc",
                                           "arcs-3planes.nc", "rapid-into-stock.nc")] + \
           [CORPUS / n for n in ("engrave.ngc", "3dtest.ngc", "bear.nc")]
BRUTE = 11          # points per axis of the brute-force grid (coarser than the search's 0.5 mm)


@pytest.mark.parametrize("path", PROGRAMS, ids=lambda p: p.name)
def test_best_placement_is_best_conditioned_and_fits(path):
    """kappa max at the chosen origin is at most the centre's and --origin auto's, and at most a
    brute-force grid's least over the same box (on every piece end of the path); the path and
    the stock fit there (no error, no placement finding), and each placement's cycle time is
    reported."""
    if not path.exists():
        pytest.skip("shared corpus absent")
    res = run_job(path, JobOptions(origin="best", simulate=False, jerk_limit=False, write_setpoints=False))
    pl = res.placement
    best = pl["best"]
    assert best["fits"] and best["cycle_time_s"] > 0
    assert np.allclose(res.machine.program_origin, best["origin_mm"])
    for other in ("centre", "auto"):
        if pl[other]["fits"]:
            assert best["kappa_max"] <= pl[other]["kappa_max"] + 1e-12
            assert pl[other]["cycle_time_s"] > 0
    # nothing about the workspace or the stock's fit is found there
    assert not {f.code for f in res.findings} & {"OUT_OF_WORKSPACE", "STOCK_OUTSIDE_CUBE", "ORIGIN_ASSUMED",
                                                  "PLACEMENT_ADVICE"}
    assert res.reach.inside and res.reach.kappa_max == pytest.approx(best["kappa_max"], rel=1e-12)
    assert "--origin best" in res.report["origin_note"] and res.report["placement"] == pl
    # a brute-force grid over the same box, every piece end of the path: no better within its step
    centre = res.machine.with_origin(np.asarray(pl["centre"]["origin_mm"]))
    r0 = reach.check(res.program.motions, centre)
    lo, hi = placement.origin_box(r0, centre, res.stock)
    rel = placement.path_points(r0, centre)
    axes = [np.linspace(lo[i], hi[i], BRUTE) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    brute = placement.kappa_max(centre, rel, grid)
    found = placement.kappa_max(centre, rel, np.asarray(best["origin_mm"]))[0]
    assert found <= brute.min() * (1 + 1e-3)
    # and the search's figure is the real check's (the active set reached the path's worst point)
    assert found == pytest.approx(best["kappa_max"], rel=1e-4)


def test_the_cartesian_machine_is_placed_by_its_cycle_time():
    """kappa is 1 everywhere on the Cartesian machine: every placement ties, the cycle time
    decides, and the chosen one is no slower than the centre's."""
    res = run_job(ROOT / "samples" / "pocket-helical.nc",
                  JobOptions(machine=Machine.cartesian(), origin="best", simulate=False, jerk_limit=False,
                             write_setpoints=False))
    pl = res.placement
    assert pl["best"]["kappa_max"] == pytest.approx(1.0) and pl["centre"]["kappa_max"] == pytest.approx(1.0)
    assert pl["best"]["cycle_time_s"] <= pl["centre"]["cycle_time_s"] + 1e-9


def test_a_program_too_wide_for_the_cube_keeps_the_usual_advice():
    """leaves-workspace.nc fits nowhere: --origin best says so, program zero stays, and the
    workspace finding and its advice are the ones the centre gives."""
    res = run_job(ROOT / "samples" / "leaves-workspace.nc",
                  JobOptions(origin="best", simulate=False, write_setpoints=False))
    codes = [f.code for f in res.findings]
    assert res.placement is None and "OUT_OF_WORKSPACE" in codes
    assert any(f.code == "PLACEMENT_ADVICE" and "--origin best" in f.message for f in res.findings)


def test_origin_best_on_the_command_line(tmp_path):
    """``--origin best`` is accepted and its comparison printed in the summary."""
    from click.testing import CliRunner
    from orthoglide_cam.cli import main
    r = CliRunner().invoke(main, [str(ROOT / "samples" / "engrave.nc"), "--origin", "best", "--check", "--no-sim",
                                  "--no-jerk-limit"])
    assert r.exit_code == 0, r.output
    assert "(--origin best): kappa max" in r.output and "; centre kappa max" in r.output


def test_best_part_offset_on_the_table_machine():
    """--origin best on the 5-axis table machine searches the part's place on the table
    (table.part_offset_mm): kappa max there is at most the machine file's place's and a
    brute-force grid's least over the same box (7 x 7 x 7, on the same points), it fits, and the
    cycle time is reported."""
    from dataclasses import replace as dc_replace
    m = Machine.from_toml(ROOT / "samples" / "machine-5axis.toml")
    path = ROOT / "samples" / "5axis" / "indexed-ac.nc"
    res = run_job(path, JobOptions(machine=m, origin="best", simulate=False, jerk_limit=False, write_setpoints=False))
    pl = res.placement
    best, given = pl["best"], pl["given"]
    assert best["fits"] and best["cycle_time_s"] > 0 and given["cycle_time_s"] > 0
    assert best["kappa_max"] <= given["kappa_max"] + 1e-12
    assert best["body_clearance_mm"] is not None and best["body_clearance_mm"] > 0
    assert np.allclose(res.machine.kinematics.part_offset_mm, best["part_offset_mm"])
    assert not {f.code for f in res.findings} & {"OUT_OF_WORKSPACE", "STOCK_OUTSIDE_CUBE", "PLACEMENT_ADVICE"}
    assert "table.part_offset_mm" in res.report["origin_note"]
    kin = m.kinematics
    seg = reach.table_segments(res.program.motions, m)
    X = placement.subsample(np.unique(np.concatenate([np.c_[seg.start, seg.start_angles],
                                                      np.c_[seg.end, seg.end_angles]]), axis=0))
    side = kin.cube_max - kin.cube_min
    lo, hi = kin.part_offset_mm - side / 2, kin.part_offset_mm + side / 2
    axes = [np.linspace(lo[i], hi[i], 7) for i in range(3)]

    def kmax(o):
        k = dc_replace(kin, part_offset_mm=np.asarray(o, float))
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.inf if np.any(k.reachability(X)) else float(k.condition_number(X).max())
    brute = min(kmax(o) for o in np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3))
    assert kmax(best["part_offset_mm"]) <= brute * (1 + 1e-3)
    # and --origin X,Y,Z still does not apply there
    from orthoglide_cam.errors import OrthoglideError
    with pytest.raises(OrthoglideError, match="--origin best searches that"):
        run_job(path, JobOptions(machine=m, origin=(0.0, 0.0, 0.0), simulate=False, write_setpoints=False))
