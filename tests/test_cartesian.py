"""The Cartesian (serial PPP) kinematics through the same seam as the Orthoglide: IK = identity,
J = I, the reach check is the cube, straight rapids take the closed-form trapezoid, and the whole
pipeline runs on the samples with --machine cartesian (and a machine file saying so)."""
import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from orthoglide_cam import Machine, MachineFileError
from orthoglide_cam import kinematics as K
from orthoglide_cam.cli import main
from orthoglide_cam.job import JobOptions, run_job
from orthoglide_cam.output import setpoints

ROOT = Path(__file__).resolve().parents[1]
C = Machine.preset("cartesian")
RNG = np.random.default_rng(7)


def _points_around_cube(n=20000, pad=40.0):
    lo, hi = C.cube_min - pad, C.cube_max + pad
    return lo + RNG.random((n, 3)) * (hi - lo)


def test_same_cube_and_frame_as_the_prototype():
    proto = Machine.default()
    assert isinstance(C.kinematics, K.Cartesian) and C.kinematics.name == "cartesian"
    assert np.array_equal(C.cube_min, proto.cube_min) and np.array_equal(C.cube_max, proto.cube_max)
    assert np.array_equal(C.program_origin, proto.program_origin)
    assert np.array_equal(C.joint_min, C.cube_min) and np.array_equal(C.joint_max, C.cube_max)
    assert np.array_equal(C.joint_velocity_mm_s, proto.joint_velocity_mm_s)
    assert C.kinematics.joint_names == ("x", "y", "z") and C.kinematics.n_joints == 3


def test_ik_is_identity_and_fk_its_inverse():
    P = _points_around_cube(1000, pad=500.0)       # anywhere: the IK domain is all of space
    assert np.array_equal(C.ik(P), P)
    assert np.array_equal(C.fk(P), P)
    shifted = C.replace(joint_offset_mm=np.array([10.0, -5.0, 2.5]))
    assert np.allclose(shifted.ik(P), P + [10.0, -5.0, 2.5], rtol=0, atol=1e-12)
    assert np.allclose(shifted.fk(shifted.ik(P)), P, rtol=0, atol=1e-12)


def test_jacobian_is_identity_and_psi_one():
    P = _points_around_cube(500)
    assert np.array_equal(C.inverse_jacobian(P), np.broadcast_to(np.eye(3), (500, 3, 3)))
    assert np.array_equal(C.jacobian(P), np.broadcast_to(np.eye(3), (500, 3, 3)))
    assert np.array_equal(C.velocity_factors(P), np.ones((500, 3)))
    assert np.array_equal(C.condition_number(P), np.ones(500))
    assert C.kinematics.speed_bound_factor == 1.0
    dP, ddP = RNG.normal(size=(500, 3)), RNG.normal(size=(500, 3))
    rho, d1, d2 = C.joint_path(P, dP, ddP)
    assert np.array_equal(rho, P) and np.array_equal(d1, dP) and np.array_equal(d2, ddP)


def test_reach_check_is_exactly_the_cube():
    P = _points_around_cube()
    # points on the faces too, and just past them
    face = C.cube_min + RNG.random((600, 3)) * (C.cube_max - C.cube_min)
    face[:200, 0], face[200:400, 1], face[400:, 2] = C.cube_max[0], C.cube_min[1], C.cube_max[2]
    P = np.vstack([P, face, face + [1e-3, 0, 0], face - [0, 1e-3, 0]])
    inside = np.all((P >= C.cube_min) & (P <= C.cube_max), axis=1)
    flags = C.reachability(P, cube_tolerance_mm=0.0)
    assert np.array_equal(flags == 0, inside)
    assert np.all(flags[~inside] == (K.OUTSIDE_CUBE | K.OUTSIDE_STROKE))   # never a domain or psi flag
    assert 0.2 < inside.mean() < 0.8
    margin = C.cube_margin(P)
    assert np.array_equal(margin >= 0, inside)


def _trapezoid_s(D, v, a):
    return D / v + v / a if D >= v * v / a else 2.0 * math.sqrt(D / a)


@pytest.mark.parametrize("move,delta", [
    ("G0 X90", (90.0, 0, 0)),                 # single axis, no cruise (v^2/a = 100 mm > 90)
    ("G0 Y-95", (0, -95.0, 0)),               # single axis with a cruise (v^2/a = 62.5 mm)
    ("G0 X80 Y70 Z-60", (80.0, 70.0, -60.0)),  # diagonal: the binding joint sets the profile
    ("G0 X1 Y1 Z1", (1.0, 1.0, 1.0)),         # short diagonal
])
def test_straight_rapid_takes_the_closed_form_trapezoid(tmp_path, move, delta):
    """A straight rapid of length D along unit u on J = I: every joint moves u_i s, so the path
    speed is limited by min v_i / |u_i| and its acceleration by min a_i / |u_i| (per-joint limits
    differ here): the time-optimal profile is the trapezoid (or triangle) of those two."""
    m = C.replace(joint_velocity_mm_s=np.array([1000.0, 500.0, 800.0]),
                  joint_acceleration_mm_s2=np.array([10000.0, 4000.0, 6000.0]))
    d = np.asarray(delta, float)
    D = float(np.linalg.norm(d))
    u = np.abs(d / D)
    nz = u > 0
    v = float(np.min(m.joint_velocity_mm_s[nz] / u[nz]))
    a = float(np.min(m.joint_acceleration_mm_s2[nz] / u[nz]))
    f = tmp_path / "rapid.nc"
    f.write_text(f"G21 G90 G61\nG0 X0 Y0 Z0\n{move}\nM2\n")
    res = run_job(f, JobOptions(machine=m, write_setpoints=False, simulate=False, jerk_limit=False))
    assert res.ok and res.plan is not None
    assert res.plan.cycle_time_s == pytest.approx(_trapezoid_s(D, v, a), rel=1e-5)
    assert res.plan.peak_joint_velocity_ratio <= 1.0 + 1e-6
    assert res.plan.peak_joint_acceleration_ratio <= 1.0 + 1e-6


def test_machine_file_with_cartesian_kinematics(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('[machine]\nkinematics = "cartesian"\n[joints]\nvelocity_mm_s = 800\nacceleration_mm_s2 = 5000\n')
    m = Machine.from_toml(f)
    assert isinstance(m.kinematics, K.Cartesian) and m.name == "Cartesian (machine file)"
    assert np.array_equal(m.cube_min, C.cube_min) and np.array_equal(m.cube_max, C.cube_max)
    assert not m.limits_assumed and np.all(m.joint_velocity_mm_s == 800)
    # the cube side scales the prototype's cube about machine zero; strokes set the box directly
    f.write_text('[machine]\nkinematics = "cartesian"\n[design]\ncube_side_mm = 100\n')
    half = Machine.from_toml(f)
    assert np.allclose(half.cube_min, C.cube_min / 2) and np.allclose(half.cube_max, C.cube_max / 2)
    f.write_text('[machine]\nkinematics = "cartesian"\n[joints]\nstroke_min_mm = [0, 0, 0]\n'
                 'stroke_max_mm = [300, 200, 150]\n')
    box = Machine.from_toml(f)
    assert np.array_equal(box.cube_max, [300, 200, 150]) and np.array_equal(box.program_origin, [150, 100, 75])
    # the paper's cube through its preset
    f.write_text('[machine]\npreset = "paper"\nkinematics = "cartesian"\n')
    assert np.array_equal(Machine.from_toml(f).cube_min, Machine.paper().cube_min)


@pytest.mark.parametrize("text,message", [
    ('[machine]\nkinematics = "delta"\n', "machine.kinematics must be one of orthoglide, cartesian, orthoglide-table, got 'delta'"),
    ('[machine]\nkinematics = "cartesian"\n[design]\npsi_bounds = [0.4, 2.5]\n',
     "design.psi_bounds applies to the orthoglide and orthoglide-table kinematics, not to cartesian"),
    ('[machine]\nkinematics = "cartesian"\n[joints]\nstroke_min_mm = 50\nstroke_max_mm = 40\n',
     "joint strokes must satisfy stroke_min_mm < stroke_max_mm"),
])
def test_bad_cartesian_machine_files(tmp_path, text, message):
    f = tmp_path / "c.toml"
    f.write_text(text)
    with pytest.raises(MachineFileError) as e:
        Machine.from_toml(f)
    assert message in str(e.value) and str(f) in str(e.value)


def test_workspace_octree_is_the_box():
    from orthoglide_cam.checks import workspace as W
    ws = W.compute(C, resolution_mm=8.0)
    assert abs(ws.volume_mm3 - 200.0 ** 3) <= ws.volume_error_mm3
    assert W.contains_box(C, C.cube_min, C.cube_max).contained is True
    assert W.contains_box(C, C.cube_min, C.cube_max + [5.0, 0, 0]).contained is False
    assert W.largest_cube(ws, C).side_mm == pytest.approx(200.0, abs=0.1)
    P = _points_around_cube(5000)
    assert np.array_equal(W.reachable(C, P), C.reachability(P, cube_tolerance_mm=0.0) == 0)


def test_machine_summary_and_page(tmp_path):
    r = CliRunner().invoke(main, ["machine", "--machine", "cartesian", "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.output)
    assert s["kinematics"] == "cartesian" and s["psi_over_cube"] == [1.0, 1.0] and "leg_length_mm" not in s
    r = CliRunner().invoke(main, ["machine", "--machine", "cartesian"])
    assert r.exit_code == 0 and "kinematics          cartesian" in r.output
    page = tmp_path / "c.html"
    r = CliRunner().invoke(main, ["machine", "--machine", "cartesian", "--report", str(page), "--resolution", "10"])
    assert r.exit_code == 0, r.output
    text = page.read_text()
    assert "cartesian" in text and "psi = 1" in text


@pytest.mark.slow
def test_samples_end_to_end_on_the_cartesian(tmp_path):
    """Every sample through the whole command (simulation, setpoints, JSON, HTML) on
    --machine cartesian: the same verdicts as on the Orthoglide (same cube, and the samples that
    leave it leave it on both), setpoints that are the tool path itself (joint = tool coordinate)."""
    golden = json.loads((ROOT / "tests" / "data" / "golden.json").read_text())["samples"]
    parts = sorted((ROOT / "samples").glob("*.nc"))
    r = CliRunner().invoke(main, [*map(str, parts), "--machine", "cartesian", "--json", str(tmp_path / "{name}.json"),
                                  "--report", str(tmp_path / "{name}.html"), "-o", str(tmp_path), "-q",
                                  "--rate", "200"])
    assert r.exit_code in (0, 1), r.output
    for p in parts:
        rep = json.loads((tmp_path / (p.name + ".json")).read_text())
        assert "leg_length_mm" not in rep["machine"] and rep["machine"]["name"].startswith("Cartesian")
        assert rep["ok"] == (golden[p.name]["exit"] == 0), p.name
        codes = sorted({f["code"] for f in rep["findings"] if f["severity"] == "error"})
        want = sorted({f["code"] for f in golden[p.name]["report"]["findings"] if f["severity"] == "error"})
        assert codes == want, p.name
        assert (tmp_path / (p.name + ".html")).stat().st_size > 10000
        sp = tmp_path / (p.name + ".setpoints.csv")
        if rep["ok"]:
            assert sp.exists(), p.name
            assert rep["workspace"]["psi_min"] == 1.0 and rep["workspace"]["kappa_max"] == 1.0
            t, rho, line = setpoints.read(sp)
            assert np.all(rho >= C.cube_min - 1e-6) and np.all(rho <= C.cube_max + 1e-6)
            # within 1.005 x the joint limits by finite differences (as on the Orthoglide)
            v = np.abs(np.diff(rho, axis=0)) * 200.0
            assert np.all(v <= 1.005 * C.joint_velocity_mm_s + 1e-9)
