"""The compiled TOPP-RA passes (``timing/topp_kernel.py``) against toppra itself: the same
controllable sets and the same profile, bit for bit, on hand-built instances and on every window
the planner solves for the samples and the corpus programs."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import toppra.algorithm as talgo

from orthoglide_cam.errors import OrthoglideError
from orthoglide_cam.job import JobOptions, run_job
from orthoglide_cam.machine import Machine
from orthoglide_cam.timing import plan as planmod
from orthoglide_cam.timing import topp_kernel

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT / ".." / "shared" / "corpus"


class _Line:
    """A joint path for toppra with given one-sided derivatives at its gridpoints."""

    def __init__(self, grid, d1, d2):
        self.grid, self.d1, self.d2 = grid, d1, d2

    def sides(self, ss, which):
        return (self.d1, self.d2), (self.d1, self.d2)

    def __call__(self, ss, order=0):
        return (self.d1 * 0, self.d1, self.d2)[order]

    @property
    def dof(self):
        return self.d1.shape[1]

    @property
    def path_interval(self):
        return np.array([0.0, self.grid[-1]])

    @property
    def waypoints(self):
        return None


def _both(grid, d1, d2, x_up, alim, sd_start, margin=None):
    path = _Line(grid, d1, d2)
    cons = [planmod.PathSpeedConstraint(x_up, d1.shape[1]),
            planmod.OneSidedAccelerationConstraint(alim, "joint", margin)]
    algo = talgo.TOPPRA(cons, path, gridpoints=grid, solver_wrapper="seidel")
    _, sd_ref, _, K_ref = algo.compute_parameterization(sd_start, 0.0, return_data=True)
    rows = topp_kernel.stage_rows(cons, path, np.array(grid))
    sd, K = topp_kernel.solve(*rows, np.diff(grid), sd_start, 0.0)
    return sd_ref, K_ref, sd, K


@pytest.mark.parametrize("seed", range(40))
def test_random_instances_match_toppra(seed):
    """Curved joint paths (rho'' away from 0), speed bounds that bind here and there, margins,
    starts inside and outside the controllable set: the sets and the profile are toppra's."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 400))
    grid = np.concatenate([[0.0], np.cumsum(rng.uniform(0.01, 2.0, n))])
    d1 = rng.normal(size=(n + 1, 3))
    d2 = rng.normal(scale=rng.choice([0.0, 0.01, 1.0]), size=(n + 1, 3))
    x_up = rng.uniform(1e2, 1e6, n + 1)
    margin = rng.uniform(0.8, 1.0, n) if seed % 2 else None
    sd_start = float(rng.choice([0.0, 10.0, 1e3]))
    sd_ref, K_ref, sd, K = _both(grid, d1, d2, x_up, np.full(3, 1e4), sd_start, margin)
    np.testing.assert_array_equal(K, K_ref)
    if sd_ref is None:
        assert np.isnan(sd).all()
    else:
        np.testing.assert_array_equal(sd, sd_ref)


def _comparing(monkeypatch):
    """plan._solve solving every window both ways and requiring the same profile (window by
    window: the one-pass solve of short stretches is the same profile, test_plan says)."""
    monkeypatch.setattr(planmod, "BATCH_POINTS", 0)
    solve = planmod._solve
    count = {"windows": 0, "gridpoints": 0}

    def both(jp, grid_local, x_up, cons, sd_start, sd_end, margin=None, compiled=True):
        ref = solve(jp, grid_local, x_up, cons, sd_start, sd_end, margin, compiled=False)
        got = solve(jp, grid_local, x_up, cons, sd_start, sd_end, margin, compiled=True)
        assert (ref is None) == (got is None)
        if ref is not None:
            np.testing.assert_array_equal(got, ref)
        count["windows"] += 1
        count["gridpoints"] += len(grid_local)
        return got
    monkeypatch.setattr(planmod, "_solve", both)
    return count


def _programs(folder):
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in (".nc", ".ngc", ".gcode", ".tap", ".g")
                  and p.is_file())


CASES = {
    "samples": (ROOT / "samples", lambda: Machine.default()),
    # the Cartesian acceleration limit: a second constraint's rows after the joints'
    "samples-tip": (ROOT / "samples", lambda: replace(Machine.default(), cartesian_acceleration_mm_s2=3000.0)),
    "5axis": (ROOT / "samples" / "5axis", lambda: Machine.from_toml(ROOT / "samples" / "machine-5axis.toml")),
    "programs": (CORPUS / "programs", lambda: Machine.default()),
    "programs-more": (CORPUS / "programs-more", lambda: Machine.default()),
}


@pytest.mark.slow
# programs/ (53 s, the default suite's second longest test) nightly too: its golden outputs, in the
# default suite, would show a profile the compiled passes changed; the samples' windows stay here
@pytest.mark.parametrize("case", ["samples", "samples-tip", "5axis",
                                  pytest.param("programs", marks=pytest.mark.nightly),
                                  pytest.param("programs-more", marks=pytest.mark.nightly)])
def test_every_window_matches_toppra(monkeypatch, case):
    """Every window TOPP-RA solves for these programs (their default placement), toppra's and the
    compiled passes' profiles identical."""
    where, machine = CASES[case]
    if not where.is_dir():
        pytest.skip("shared corpus absent")
    count = _comparing(monkeypatch)
    planned = 0
    for path in _programs(where):
        try:
            res = run_job(path, JobOptions(machine=machine(), simulate=False, write_setpoints=False,
                                           jerk_limit=False))
        except OrthoglideError:       # a program the command refuses (its test is elsewhere)
            continue
        planned += res.plan is not None
    assert planned >= 1 and count["windows"] >= 5, count


@pytest.mark.parametrize("name", ["pocket-helical.nc", "rapid-into-stock.nc", "engrave.nc"])
def test_the_compiled_speed_bounds_are_the_numpy_ones_bit_for_bit(name):
    """``topp_kernel.speed_bounds`` (a window's bounds on sdot^2 from the joint velocity limits
    and the feed) against ``plan._x_upper``'s numpy form at every gridpoint of a program, both
    sides of every join, on both machines: the same bits, rapids' infinite bound included,
    and a tangent of zero length (the feed bound infinite by IEEE division, as in numpy)."""
    from orthoglide_cam import gcode
    from orthoglide_cam.path import toolpath as tpmod
    prog = gcode.interpret(Path(__file__).resolve().parents[1] / "samples" / name)
    for machine in (Machine.default(), Machine.cartesian()):
        tp = tpmod.build(prog.motions, machine, program=prog)
        s = np.linspace(0.0, tp.s0[-1], 20_001)
        for seg in (tp.segment_at(s), np.maximum(tp.segment_at(s) - 1, 0)):
            P, dP, ddP = tp.evaluate(s, seg)
            dP[::997] = 0.0
            _, drho, _ = machine.joint_path(P, dP, ddP)
            with np.errstate(divide="ignore", invalid="ignore"):
                ref = planmod._x_upper(tp, machine, seg, dP, drho)
            got = planmod._x_upper(tp, machine, seg, dP, drho, compiled=True)
            assert np.isinf(ref[1]).any()
            for a, b in zip(got, ref):
                np.testing.assert_array_equal(a, b)
