"""Identity mode on a table machine (``table.mode = "identity"``: LinuxCNC trivkins / switchkins
M429), end to end: programs written by 4-axis CAM posts, x, y, z in the machine frame and the
angles only turning the part under the tool (kinematics/table.py, stock_table.py)."""
from pathlib import Path

import numpy as np
import pytest

from orthoglide_cam import Machine
from orthoglide_cam.output import setpoints
from orthoglide_cam.job import JobOptions, run_job

ROOT = Path(__file__).resolve().parent.parent
CORPUS = ROOT.parent / "shared" / "corpus"
SAMPLE_4AXIS = ROOT / "samples" / "machine-4axis.toml"

BC_IDENTITY = {
    "machine": {"kinematics": "orthoglide-table"},
    "table": {"layout": "BC", "mode": "identity",
              "b_range_deg": [-10.0, 100.0], "b_velocity_deg_s": 90.0, "b_acceleration_deg_s2": 900.0,
              "c_range_deg": [-360.0, 360.0], "c_velocity_deg_s": 180.0, "c_acceleration_deg_s2": 1800.0,
              # program zero on the B axis, 40 mm in from the cube's middle towards -X
              "x_rot_point_mm": -66.795, "y_rot_point_mm": -26.795, "z_rot_point_mm": -66.795,
              "part_offset_mm": [0.0, 0.0, 0.0]}}


def test_the_4axis_sample_loads_in_identity_mode():
    m = Machine.from_toml(SAMPLE_4AXIS)
    k = m.kinematics
    assert k.layout == "A" and k.mode == "identity" and not k.part_offset_assumed
    # program zero on the A axis: the machine point of program zero is the rotation point at any A
    for a in (0.0, -90.0, -360.0):
        assert np.allclose(k.tool_point([[0.0, 0.0, 0.0, a]]), [k.rot_point_mm], atol=1e-12)
    assert k.describe()["table_mode"] == "identity"
    from click.testing import CliRunner
    from orthoglide_cam.cli import main
    res = CliRunner().invoke(main, ["machine", "--machine", str(SAMPLE_4AXIS)])
    assert res.exit_code == 0 and "table mode          identity: x, y, z in the machine frame" in res.output


@pytest.mark.skipif(not (CORPUS / "programs" / "b-index.ngc").exists(), reason="corpus absent")
def test_b_index_on_a_bc_identity_machine(tmp_path):
    """b-index.ngc (inch, an indexing B: ``b45`` / ``b90`` / ``b0`` between X moves at Z0) with a
    stated stock under program zero whose top face the tool runs on: OK, nothing removed, and while
    B indexes the Orthoglide's joints stand still (identity: turning the table does not move the
    tool point), where under TCP they would swing the tool about the B axis."""
    m = Machine.from_dict(BC_IDENTITY)
    res = run_job(CORPUS / "programs" / "b-index.ngc",
                  JobOptions(machine=m, out_dir=str(tmp_path), stock="-20,-10,-20,20,10,0", tools=("0:flat:6",)))
    assert res.ok, res.findings
    assert [f.code for f in res.findings if f.severity != "info"] == []
    assert res.sim is not None and abs(res.sim.removed_volume_mm3) < 1e-6
    t, rho, line = setpoints.read(res.outputs["setpoints"])
    assert rho.shape[1] == 5
    r = setpoints.finite_difference_ratios(rho, m.servo_rate_hz, res.machine)
    assert r["peak_joint_velocity_ratio"] <= 1.005 and r["peak_joint_acceleration_ratio"] <= 1.01
    assert r["peak_joint_jerk_ratio"] <= 1.01
    assert np.all(rho >= res.machine.kinematics.joint_min_mm - 1e-9)
    assert np.all(rho <= res.machine.kinematics.joint_max_mm + 1e-9)
    assert {0.0, 45.0, 90.0} <= set(np.round(rho[:, 3], 9)) and np.all(rho[:, 4] == 0.0)
    turning = np.abs(np.gradient(rho[:, 3])) > 1e-9
    for b_line in (8, 10, 12):          # b45, b90, b0: while B turns, rho1..3 stand still
        on = turning & (line == b_line)
        assert on.sum() > 100
        assert np.ptp(rho[on, :3], axis=0).max() < 1e-9


def test_identity_reach_names_the_machine_frame_and_a_turn_moves_no_tool_point(tmp_path):
    """In identity mode a turn of the table does not move the tool point: a half turn of A with
    the tool 150 mm from the axis stays in the cube (under TCP it would swing it out), and a point
    out of the cube is named in the machine frame from program zero."""
    m = Machine.from_toml(SAMPLE_4AXIS)
    part = tmp_path / "p.ngc"
    part.write_text("G21 G90\nG0 X0 Y0 Z150\nG1 A-180 F3600\nG0 X150\nM2\n")
    res = run_job(part, JobOptions(machine=m, out_dir=str(tmp_path), simulate=False))
    out = [f for f in res.findings if f.code == "OUT_OF_WORKSPACE"]
    assert len(out) == 1 and out[0].line == 4, res.findings
    assert "Z150.000 A-180.000 (machine frame, from program zero)" in out[0].message
    tcp = Machine.from_toml(SAMPLE_4AXIS)
    from dataclasses import replace
    tcp = tcp.replace(kinematics=replace(tcp.kinematics, mode="tcp"))
    res = run_job(part, JobOptions(machine=tcp, out_dir=str(tmp_path), simulate=False))
    lines = sorted({f.line for f in res.findings if f.code == "OUT_OF_WORKSPACE"})
    assert 3 in lines and "(part frame)" in next(f.message for f in res.findings if f.code == "OUT_OF_WORKSPACE")


UGS = CORPUS / "programs-more" / "ugs__rotation.ngc"


def _ugs_rotation(tmp_path, lines):
    """The program, or its first ``lines`` lines with an M30 (a whole pass and more of A)."""
    if lines is None:
        return UGS
    head = UGS.read_text().splitlines()[:lines]
    p = tmp_path / "ugs__rotation-head.ngc"
    p.write_text("\n".join(head + ["M30", ""]))
    return p


@pytest.mark.parametrize("lines,a_min", [
    pytest.param(3000, None, id="first-3000-lines"),
    pytest.param(None, -360.0, id="whole", marks=pytest.mark.nightly),   # 540 s under load
])
@pytest.mark.skipif(not UGS.exists(), reason="corpus absent")
def test_ugs_rotation_on_the_4axis_identity_sample(tmp_path, lines, a_min):
    """ugs__rotation.ngc (a gmax 4-axis post: X 0..81 along the A axis, Z 15..50 the radius, A
    0..-360 in 1571 steps, 51,541 moves at F100 mm/min) on samples/machine-4axis.toml: the tool
    path, reach and retiming end to end, without the stock removal (51k pose hulls: minutes), a
    4-column stream (rho1..rho3, a) at 50 Hz within every joint's limits by finite differences.
    The default suite runs its first 3000 lines; the whole program is nightly."""
    m = Machine.from_toml(SAMPLE_4AXIS)
    res = run_job(_ugs_rotation(tmp_path, lines),
                  JobOptions(machine=m, out_dir=str(tmp_path), simulate=False, rate_hz=50.0, fmt="npz"))
    codes = {f.code: f for f in res.findings}
    print(sorted((f.severity, f.code) for f in res.findings), res.plan.cycle_time_s if res.plan else None)
    assert res.ok, res.findings
    assert "OUT_OF_WORKSPACE" not in codes
    t, rho, line = setpoints.read(res.outputs["setpoints"])
    assert rho.shape[1] == 4
    k = res.machine.kinematics
    assert np.all(rho >= k.joint_min_mm - 1e-9) and np.all(rho <= k.joint_max_mm + 1e-9)
    assert rho[:, 3].max() == pytest.approx(0.0) and rho[:, 3].min() < -1.0       # A turns
    if a_min is not None:
        assert rho[:, 3].min() == pytest.approx(a_min)
    r = setpoints.finite_difference_ratios(rho, 50.0, res.machine)
    assert r["peak_joint_velocity_ratio"] <= 1.005 and r["peak_joint_acceleration_ratio"] <= 1.01
    assert r["peak_joint_jerk_ratio"] <= 1.01
