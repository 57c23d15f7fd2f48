"""The Orthoglide with a rotary table on its base (kinematics/table.py, issue #16's foundation):
LinuxCNC's xyzac-trt / xyzbc-trt formulas composed with the Orthoglide, and the [table] section."""
import re
from pathlib import Path

import numpy as np
import pytest

from orthoglide_cam import Machine, MachineFileError
from orthoglide_cam import kinematics as K
from orthoglide_cam.kinematics.table import OrthoglideTable

from conftest import table_machine
from table_moves import AXES

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "samples" / "machine-5axis.toml"


def same_orthoglide(a, b) -> bool:
    return (a.design == b.design and a.leg_length_mm == b.leg_length_mm
            and all(np.array_equal(getattr(a, f), getattr(b, f))
                    for f in ("joint_min_mm", "joint_max_mm", "joint_offset_mm")))


def lcnc_ac(w, a, c, r, dy, dz):
    """trtfuncs.c xyzac_inverse with conventional-directions false (con = -1) and tool offset 0,
    transcribed term by term: world point w -> machine point."""
    ar, cr = np.radians(a), np.radians(c)
    X, Y, Z = w[:, 0] - r[0], w[:, 1] - r[1], w[:, 2] - r[2]
    sa, ca, sc, cc = np.sin(ar), np.cos(ar), np.sin(cr), np.cos(cr)
    x = cc * X - sc * Y + r[0]
    y = sc * ca * X + cc * ca * Y - sa * Z - ca * dy + sa * dz + dy + r[1]
    z = sc * sa * X + cc * sa * Y + ca * Z - sa * dy - ca * dz + dz + r[2]
    return np.stack([x, y, z], 1)


def lcnc_bc(w, b, c, r, dx, dz):
    """trtfuncs.c xyzbc_inverse, con = -1, tool offset 0."""
    br, cr = np.radians(b), np.radians(c)
    X, Y, Z = w[:, 0] - r[0], w[:, 1] - r[1], w[:, 2] - r[2]
    sb, cb, sc, cc = np.sin(br), np.cos(br), np.sin(cr), np.cos(cr)
    dpx = -cb * dx - sb * dz + dx
    dpz = sb * dx - cb * dz + dz
    x = cc * cb * X - sc * cb * Y + sb * Z + dpx + r[0]
    y = sc * X + cc * Y + r[1]
    z = -cc * sb * X + sc * sb * Y + cb * Z + dpz + r[2]
    return np.stack([x, y, z], 1)


def random_poses(k, n, seed, box=40.0):
    """Part points within +-box mm of program zero, angles uniform over the table's travel."""
    rng = np.random.default_rng(seed)
    lo = np.array([a.range_deg[0] for a in k.axes])
    hi = np.array([a.range_deg[1] for a in k.axes])
    return np.hstack([rng.uniform(-box, box, (n, 3)), lo + rng.random((n, len(lo))) * (hi - lo)])


# ------------------------------------------------------------------ the pivots, by hand
def test_a_90_with_offsets_by_hand():
    # r = (5, -7, 3), d = (0, 4, 20); part point p = (0, 10, 0), A = 90, C = 0.
    # w - r = p; u = R_c p = (0, 10, 0); u - d = (0, 6, -20); R_x(90) (x, y, z) = (x, -z, y)
    # gives (0, 20, 6); Q = r + d + (0, 20, 6) = (5, -7 + 4 + 20, 3 + 20 + 6) = (5, 17, 29).
    k = table_machine("AC", rot=(5, -7, 3), y_offset_mm=4.0, z_offset_mm=20.0).kinematics
    assert np.allclose(k.tool_point([0, 10, 0, 90, 0]), [[5, 17, 29]], atol=1e-12)
    # without offsets the part point just turns about the A axis through r: (5, -7, 13)
    k0 = table_machine("AC", rot=(5, -7, 3)).kinematics
    assert np.allclose(k0.tool_point([0, 10, 0, 90, 0]), [[5, -7, 13]], atol=1e-12)


def test_c_90_turns_x_into_y():
    # LinuxCNC's default direction: C = +90 carries the part's +X onto machine +Y (right-handed
    # about +Z: x = cc X - sc Y = 0, y = sc X + cc Y = 10).
    k = table_machine("AC").kinematics
    assert np.allclose(k.tool_point([10, 0, 0, 0, 90]), [[0, 10, 0]], atol=1e-12)
    assert np.allclose(k.tool_point([0, 10, 0, 0, 90]), [[-10, 0, 0]], atol=1e-12)


def test_a_and_c_combined_by_hand():
    # d = (0, 0, 20), p = (10, 0, 0), A = C = 90: u = R_z(90) p = (0, 10, 0); u - d = (0, 10, -20);
    # R_x(90) -> (0, 20, 10); Q = d + (0, 20, 10) = (0, 20, 30).
    k = table_machine("AC", z_offset_mm=20.0).kinematics
    assert np.allclose(k.tool_point([10, 0, 0, 90, 90]), [[0, 20, 30]], atol=1e-12)


def test_bc_by_hand():
    # d = (5, 0, 20), p = (10, 0, 0), B = 90: u - d = (5, 0, -20); R_y(90) (x, y, z) = (z, y, -x)
    # gives (-20, 0, -5); Q = d + that = (-15, 0, 15). With C = 90 too: u = (0, 10, 0),
    # u - d = (-5, 10, -20) -> (-20, 10, 5); Q = (-15, 10, 25).
    k = table_machine("BC", x_offset_mm=5.0, z_offset_mm=20.0).kinematics
    assert np.allclose(k.tool_point([10, 0, 0, 90, 0]), [[-15, 0, 15]], atol=1e-12)
    assert np.allclose(k.tool_point([10, 0, 0, 90, 90]), [[-15, 10, 25]], atol=1e-12)
    # B = +90 turns the part's +Z onto machine +X (right-handed about +Y)
    k0 = table_machine("BC").kinematics
    assert np.allclose(k0.tool_point([0, 0, 10, 90, 0]), [[10, 0, 0]], atol=1e-12)


def test_part_offset_places_program_zero_relative_to_the_rotation_point():
    k = table_machine("AC", rot=(1, 2, 3), part_offset_mm=[0, 0, 30]).kinematics
    assert np.allclose(k.tool_point([0, 0, 0, 0, 0]), [[1, 2, 33]], atol=1e-12)
    # A = 90 swings program zero (30 mm above r on the A axis's normal) to -Y: (1, 2 - 30, 3)
    assert np.allclose(k.tool_point([0, 0, 0, 90, 0]), [[1, -28, 3]], atol=1e-12)


@pytest.mark.parametrize("layout", ["AC", "BC", "A"])
def test_formulas_are_linuxcnc_trtfuncs(layout):
    """Random poses against the transcribed LinuxCNC formulas (xyzac for A: C = 0)."""
    r, d = np.array([-26.795, -20.0, -66.795]), {"AC": (0, 4.0, -25.0), "BC": (7.0, 0, -25.0), "A": (0, 4.0, -25.0)}[layout]
    off = {q: v for q, v in zip("xyz", d) if q in K.table.OFFSETS_OF[layout]}
    k = table_machine(layout, rot=r, part_offset_mm=[3.0, -2.0, 30.0],
                      **{f"{q}_offset_mm": v for q, v in off.items()}).kinematics
    X = random_poses(k, 300, 7)
    w = X[:, :3] + r + [3.0, -2.0, 30.0]
    if layout == "AC":
        Q = lcnc_ac(w, X[:, 3], X[:, 4], r, d[1], d[2])
    elif layout == "A":
        Q = lcnc_ac(w, X[:, 3], 0 * X[:, 3], r, d[1], d[2])
    else:
        Q = lcnc_bc(w, X[:, 3], X[:, 4], r, d[0], d[2])
    assert np.abs(k.tool_point(X) - Q).max() < 1e-12


# ------------------------------------------------------------------ IK, FK, J^-1, joint path
OFFSETS = {"AC": {"y_offset_mm": 4.0, "z_offset_mm": -25.0}, "BC": {"x_offset_mm": 6.0, "z_offset_mm": -25.0},
           "A": {"y_offset_mm": -3.0, "z_offset_mm": 10.0}}


def offset_table(layout, mode="tcp"):
    return table_machine(layout, rot=(-26.795, -26.795, -66.795), part_offset_mm=[0, 0, 30], mode=mode,
                         **OFFSETS[layout]).kinematics


@pytest.fixture(params=[(lay, mode) for mode in ("tcp", "identity") for lay in ("AC", "BC", "A")],
                ids=lambda p: "-".join(p))
def kin(request):
    return offset_table(*request.param)


def test_round_trip_over_the_table_ranges(kin):
    X = random_poses(kin, 2000, 1)
    ok = kin.in_domain(X)
    assert ok.mean() > 0.99
    X = X[ok]
    R = kin.ik(X)
    assert R.shape == (len(X), kin.n_joints) and kin.n_joints == kin.n_coordinates == 3 + len(kin.axes)
    back = kin.fk(R)
    assert np.abs(back[:, :3] - X[:, :3]).max() < 1e-9      # mm
    assert np.abs(back[:, 3:] - X[:, 3:]).max() < 1e-9      # deg
    # the linear joints are the Orthoglide's own IK of the machine-frame tool point
    assert np.array_equal(R[:, :3], kin.orthoglide.joints_of(kin.tool_point(X)))


def test_inverse_jacobian_matches_central_differences(kin):
    X = random_poses(kin, 300, 2)
    X = X[kin.in_domain(X)]
    h = 1e-5
    n = kin.n_coordinates
    fd = np.stack([(kin.ik(X + h * e) - kin.ik(X - h * e)) / (2 * h) for e in np.eye(n)], axis=2)
    J = kin.inverse_jacobian(X)
    assert J.shape == (len(X), n, n)
    scale = np.abs(J).max(axis=(1, 2), keepdims=True)
    assert (np.abs(fd - J) / scale).max() < 1e-6
    # and J = (J^-1)^-1 maps joint rates back to controlled rates
    assert np.allclose(np.einsum("nij,njk->nik", kin.jacobian(X), J), np.eye(n), atol=1e-9)


def test_joint_path_derivatives_match_finite_differences(kin):
    # A curve that moves every coordinate at once: a helix in the part frame while the table turns.
    n_ang = len(kin.axes)
    s = np.linspace(0, 2, 300)

    def X(s):
        ang = [40 * np.sin(s) + 20, 90 * s - 60][:n_ang]
        return np.stack([30 * np.cos(s), 25 * np.sin(2 * s), 5 * s - 10, *ang], 1)

    def dX(s):
        ang = [40 * np.cos(s), 90 + 0 * s][:n_ang]
        return np.stack([-30 * np.sin(s), 50 * np.cos(2 * s), 5 + 0 * s, *ang], 1)

    def ddX(s):
        ang = [-40 * np.sin(s), 0 * s][:n_ang]
        return np.stack([-30 * np.cos(s), -100 * np.sin(2 * s), 0 * s, *ang], 1)

    assert kin.in_domain(X(s)).all()
    rho, d1, d2 = kin.joint_path(X(s), dX(s), ddX(s))
    h = 1e-4
    fd1 = (kin.ik(X(s + h)) - kin.ik(X(s - h))) / (2 * h)
    _, d1p, _ = kin.joint_path(X(s + h), dX(s + h), ddX(s + h))
    _, d1m, _ = kin.joint_path(X(s - h), dX(s - h), ddX(s - h))
    fd2 = (d1p - d1m) / (2 * h)
    assert np.array_equal(rho, kin.ik(X(s)))
    assert np.abs(d1 - fd1).max() < 1e-6 * np.abs(d1).max()
    assert np.abs(d2 - fd2).max() < 1e-6 * np.abs(d2).max()
    # rho' = J^-1 X'
    assert np.allclose(d1, np.einsum("nij,nj->ni", kin.inverse_jacobian(X(s)), dX(s)), atol=1e-9)


# ------------------------------------------------------------------ identity mode (M429)
def test_identity_mode_by_hand():
    # r = (5, -7, 3), d = (0, 4, 20), part offset (1, 2, 3): program x, y, z = (0, 10, 0) is the
    # machine point r + part_offset + p = (6, 5, 6) whatever A and C; the joints' angles are A, C.
    k = table_machine("AC", rot=(5, -7, 3), y_offset_mm=4.0, z_offset_mm=20.0, part_offset_mm=[1, 2, 3],
                      mode="identity").kinematics
    assert k.mode == "identity"
    for a, c in [(0, 0), (90, 0), (30, -200), (-25, 45)]:
        assert np.allclose(k.tool_point([0, 10, 0, a, c]), [[6, 5, 6]], atol=1e-12)
    R = k.ik([0, 10, 0, 90, 45])
    assert np.array_equal(R[0, 3:], [90, 45])
    assert np.array_equal(R[:, :3], k.orthoglide.joints_of([[6, 5, 6]]))
    assert np.array_equal(k.sweep_radius_mm([[0, 10, 0, 90, 45]]), [0.0])
    # the part still turns: at A = 90 that machine point is, in the part frame, the TCP inverse:
    # Q - r - d = (1, 8, -17); R_x(-90) (x, y, z) = (x, z, -y) gives (1, -17, -8); + d = (1, -13, 12);
    # minus the part offset: (0, -15, 9)
    assert np.allclose(k.tool_point_in_part([[0, 10, 0, 90, 0]]), [[0, -15, 9]], atol=1e-12)
    assert np.allclose(k.machine_point([[0, -15, 9]], [[90, 0]]), [[6, 5, 6]], atol=1e-12)
    # a pure A turn: the part-frame tool point goes round the A axis (its distance from it kept)
    ang = np.linspace(0, 360, 7)
    P = k.tool_point_in_part(np.column_stack([np.zeros((7, 1)), np.full((7, 1), 10.0), np.zeros((7, 1)),
                                              ang, np.zeros(7)]))
    axis_pt = -k.part_offset_mm + k.offset_mm                   # the A axis, part frame at C = 0
    dist = np.hypot(P[:, 1] - axis_pt[1], P[:, 2] - axis_pt[2])
    assert np.allclose(dist, dist[0]) and np.allclose(P[:, 0], 0.0) and np.allclose(P[0], P[-1])
    assert np.ptp(P[:, 1]) > 10


@pytest.mark.parametrize("layout", ["AC", "BC", "A"])
def test_identity_equals_tcp_at_every_angle_zero_and_tcp_is_unchanged(layout):
    tcp, ident = offset_table(layout), offset_table(layout, "identity")
    X = random_poses(tcp, 500, 7)
    X0 = X.copy()
    X0[:, 3:] = 0.0
    assert np.allclose(ident.tool_point(X0), tcp.tool_point(X0), atol=1e-12)
    # the x, y, z columns agree there; the angle columns do not (a tcp turn moves the tool point)
    assert np.allclose(ident.inverse_jacobian(X0)[:, :, :3], tcp.inverse_jacobian(X0)[:, :, :3], atol=1e-12)
    # whatever the angles, identity's tool point is tcp's at angle 0; its angles are the joints'
    assert np.allclose(ident.tool_point(X), tcp.tool_point(X0), atol=1e-12)
    assert np.array_equal(ident.ik(X)[:, 3:], X[:, 3:])
    # the table's geometry is the same in both modes (machine_point is tcp's tool_point)
    assert np.array_equal(ident.machine_point(X[:, :3], X[:, 3:]), tcp.tool_point(X))
    assert np.allclose(ident.part_point(ident.machine_point(X[:, :3], X[:, 3:]), X[:, 3:]), X[:, :3], atol=1e-9)
    # tcp's part-frame tool point is x, y, z themselves (the same array values)
    assert np.array_equal(tcp.tool_point_in_part(X), X[:, :3])
    assert np.array_equal(tcp.machine_point(X[:, :3], X[:, 3:]), tcp.tool_point(X))


def test_zero_angles_and_offsets_are_the_plain_orthoglide_exactly():
    m = table_machine("AC")
    k, o = m.kinematics, Machine.default().kinematics
    rng = np.random.default_rng(3)
    P = o.cube_min + rng.random((500, 3)) * (o.cube_max - o.cube_min)
    X = np.hstack([P, np.zeros((500, 2))])
    assert np.array_equal(k.tool_point(X), P)
    assert np.array_equal(k.ik(X)[:, :3], o.ik(P)) and not k.ik(X)[:, 3:].any()
    J = k.inverse_jacobian(X)
    assert np.array_equal(J[:, :3, :3], o.inverse_jacobian(P))
    dP, ddP = rng.normal(size=(500, 3)), rng.normal(size=(500, 3))
    z = np.zeros((500, 2))
    for a, b in zip(k.joint_path(X, np.hstack([dP, z]), np.hstack([ddP, z])), o.joint_path(P, dP, ddP)):
        assert np.array_equal(a[:, :3], b)
    assert np.array_equal(k.velocity_factors(X), o.velocity_factors(P))
    assert np.array_equal(k.reachability(X), o.reachability(P))
    assert np.array_equal(k.fk(k.ik(X))[:, :3], o.fk(o.ik(P)))


def test_single_axis_a_machine_has_four_joints():
    m = table_machine("A", rot=(0, 0, -60), z_offset_mm=10.0)
    k = m.kinematics
    assert k.coordinate_names == ("x", "y", "z", "a") and k.joint_names == ("rho1", "rho2", "rho3", "a")
    assert k.joint_units == ("mm", "mm", "mm", "deg") and k.n_joints == 4
    assert k.joint_min_mm.tolist()[3:] == [-30.0] and k.joint_max_mm.tolist()[3:] == [110.0]
    X = np.array([[0.0, 10.0, 5.0, 90.0]])
    # w - r = p = (0, 10, 5); minus d = (0, 10, -5); R_x(90) (x, y, z) = (x, -z, y) gives (0, 5, 10);
    # Q = r + d + that = (0, 0, -60) + (0, 0, 10) + (0, 5, 10) = (0, 5, -40)
    assert np.allclose(k.tool_point(X), [[0, 5, -40]], atol=1e-12)
    R = k.ik(X)
    assert R.shape == (1, 4) and R[0, 3] == 90.0
    assert np.allclose(k.fk(R), X, atol=1e-9)
    assert k.inverse_jacobian(X).shape == (1, 4, 4)
    with pytest.raises(ValueError, match=r"\(N, 4\)"):
        k.ik([0.0, 0.0, 0.0, 0.0, 0.0])


def test_reach_flags_apply_the_cube_to_the_tool_point_and_the_travel_to_the_angles():
    k = table_machine("AC", rot=(-26.795, -26.795, -66.795)).kinematics
    inside = [0, 0, 0, 0, 0]
    # program zero is r, 60 mm above the cube floor; A = 100 swings the part point 150 mm along +Y
    # to r + 150 (0, cos 100, sin 100) = (-26.795, -52.842, 80.926): above the cube's top, 73.205
    up = [0, 150, 0, 100, 0]
    assert k.tool_point(up)[0, 2] > k.cube_max[2]
    beyond = [0, 0, 0, 120, 0]           # A past its 110 deg travel
    flags = k.reachability([inside, up, beyond])
    assert flags[0] == K.OK
    assert flags[1] & K.OUTSIDE_CUBE
    assert flags[2] == K.OUTSIDE_STROKE
    assert k.cube_margin([inside])[0] == pytest.approx(60.0, abs=1e-3)   # the cube floor is -126.79492


# ------------------------------------------------------------------ the machine file
def test_sample_machine_file_loads():
    m = Machine.from_toml(SAMPLE)
    k = m.kinematics
    assert isinstance(k, OrthoglideTable) and k.layout == "AC"
    assert k.joint_names == ("rho1", "rho2", "rho3", "a", "c")
    a, c = k.axes
    assert a.range_deg == (-30.0, 110.0) and a.velocity_deg_s == 90.0 and a.acceleration_deg_s2 == 900.0
    assert a.jerk_assumed and a.jerk_limit_deg_s3 == 50.0 * 900.0
    assert not c.jerk_assumed and c.jerk_limit_deg_s3 == 90000.0
    assert k.rot_point_mm.tolist() == [-26.795, -26.795, -66.795]
    assert k.offset_mm.tolist() == [0.0, 0.0, -25.0] and k.part_offset_mm.tolist() == [0.0, 0.0, 30.0]
    assert not k.part_offset_assumed
    # the Orthoglide inside is the prototype, built from the same keys
    assert same_orthoglide(k.orthoglide, Machine.default().kinematics)
    assert k.describe()["table_axes"]["a"]["jerk_assumed"] is True


def test_programs_run_on_a_table_machine_and_the_machine_command_describes_it(tmp_path):
    """The job runs programs on a table machine (tests/test_plan5.py); `machine` describes it:
    the table's axes and where program zero sits, the strokes of the positioning joints in mm
    (the angle joints are the axes' travel)."""
    from click.testing import CliRunner

    from orthoglide_cam.cli import main
    prog = tmp_path / "p.nc"
    prog.write_text("G21 G90\nG0 X0 Y0 Z10\nG1 X10 F600\nM2\n")
    res = CliRunner().invoke(main, [str(prog), "--machine", str(SAMPLE), "--no-sim"])
    assert res.exit_code == 0, res.output
    head = (tmp_path / "p.nc.setpoints.csv").read_text().splitlines()
    assert head[0].startswith("# NOT SIMULATED (--no-sim")     # the header says what was not checked
    assert head[1] == "t,rho1,rho2,rho3,a,c,line"
    res = CliRunner().invoke(main, ["machine", "--machine", str(SAMPLE)])
    assert res.exit_code == 0, res.output
    assert "table A axis        -30 .. 110 deg, 90 deg/s, 900 deg/s^2, jerk 4.5e+04 deg/s^3  (assumed)" in res.output
    assert "table C axis        -360 .. 360 deg, 180 deg/s, 1800 deg/s^2, jerk 9e+04 deg/s^3\n" in res.output
    # r + d + (part offset - d) at every angle 0: (-26.795, -26.795, -66.795 + 30)
    assert "program zero        [-26.795, -26.795, -36.795] mm (machine frame, every table angle 0)" in res.output
    assert "joint strokes       min [126.795, 126.795, 126.795]  max [383.788, 383.788, 383.788] mm" in res.output


BASE = {"layout": "AC", "x_rot_point_mm": 0.0, "y_rot_point_mm": 0.0, "z_rot_point_mm": -60.0,
        **AXES["a"], **AXES["c"]}


@pytest.mark.parametrize("change,needle", [
    ({"layout": "XY"}, "table.layout must be one of AC, BC, A, got 'XY'"),
    ({"mode": "m429"}, "table.mode must be one of tcp, identity (LinuxCNC switchkins: M428 / kinstype 1 = tcp, "
                       "M429 / kinstype 0 = identity), got 'm429'"),
    ({"mode": 0}, "table.mode must be a str"),
    ({"layout": 5}, "table.layout must be a str"),
    ({"a_range_deg": [10.0, -10.0]}, "table.a_range_deg must be [lowest, highest] with lowest < highest"),
    ({"a_range_deg": [10.0]}, "table.a_range_deg must be a list of 2 numbers"),
    ({"c_velocity_deg_s": 0.0}, "table.c_velocity_deg_s must be > 0"),
    ({"a_acceleration_deg_s2": -5.0}, "table.a_acceleration_deg_s2 must be > 0"),
    ({"c_jerk_deg_s3": "fast"}, "table.c_jerk_deg_s3 must be a number"),
    ({"a_jerk_deg_s3": 0.0}, "table.a_jerk_deg_s3 must be > 0"),
    ({"z_offset_mm": float("nan")}, "table.z_offset_mm must be finite"),
    ({"part_offset_mm": [0, 0]}, "table.part_offset_mm must be a list of 3 numbers"),
    ({"spin": 1}, "unknown key table.spin"),
    ({"b_range_deg": [0.0, 10.0]}, "table.b_range_deg does not apply to table.layout 'AC' (no B axis)"),
    ({"x_offset_mm": 1.0}, "table.x_offset_mm does not apply to table.layout 'AC' (LinuxCNC's module reads y-offset and z-offset)"),
    ({"layout": None}, "table.layout is required by the orthoglide-table kinematics"),
    ({"c_range_deg": None}, "table.c_range_deg is required for table.layout 'AC'"),
    ({"a_velocity_deg_s": None}, "table.a_velocity_deg_s is required for table.layout 'AC'"),
    ({"y_rot_point_mm": None}, "table.y_rot_point_mm is required by the orthoglide-table kinematics"),
])
def test_bad_table_keys_name_the_key_and_the_file(tmp_path, change, needle):
    t = {k: v for k, v in {**BASE, **change}.items() if v is not None}
    f = tmp_path / "m.toml"
    f.write_text(_toml({"machine": {"kinematics": "orthoglide-table"}, "table": t}))
    with pytest.raises(MachineFileError, match=re.escape(needle)) as e:
        Machine.from_toml(f)
    assert str(f) in str(e.value)


def test_table_keys_are_refused_on_other_kinematics_and_orthoglide_keys_accepted(tmp_path):
    f = tmp_path / "m.toml"
    f.write_text('[table]\nlayout = "AC"\n')
    with pytest.raises(MachineFileError, match="table.layout applies to the orthoglide-table kinematics, not to orthoglide"):
        Machine.from_toml(f)
    # the Orthoglide's own design keys shape the Orthoglide inside the table machine
    m = Machine.from_dict({"machine": {"kinematics": "orthoglide-table"}, "design": {"psi_bounds": [1 / 3, 3.0]},
                           "table": BASE})
    assert same_orthoglide(m.kinematics.orthoglide, Machine.paper().kinematics)
    f.write_text('[machine]\nkinematics = "cartesian"\n[design]\npsi_bounds = [0.4, 2.0]\n')
    with pytest.raises(MachineFileError, match="design.psi_bounds applies to the orthoglide and orthoglide-table kinematics, not to cartesian"):
        Machine.from_toml(f)


def test_bc_and_a_layouts_read_their_own_offsets():
    bc = table_machine("BC", x_offset_mm=5.0, z_offset_mm=20.0).kinematics
    assert bc.offset_mm.tolist() == [5.0, 0.0, 20.0] and [a.name for a in bc.axes] == ["b", "c"]
    with pytest.raises(MachineFileError, match="table.y_offset_mm does not apply to table.layout 'BC'"):
        table_machine("BC", y_offset_mm=1.0)
    with pytest.raises(MachineFileError, match=r"table.c_velocity_deg_s does not apply to table.layout 'A' \(no C axis\)"):
        table_machine("A", c_velocity_deg_s=10.0)
    assert table_machine("A").kinematics.part_offset_assumed


def _toml(data: dict) -> str:
    def val(v):
        if isinstance(v, str):
            return '"' + v + '"'
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return "nan" if v != v else repr(v)
    return "".join(f"[{sec}]\n" + "".join(f"{k} = {val(v)}\n" for k, v in t.items()) for sec, t in data.items())


def test_random_table_sections_give_a_machine_or_a_machine_file_error():
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st
    numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**6))
    values = st.one_of(numbers, st.text(max_size=3), st.sampled_from(["AC", "BC", "A"]), st.booleans(),
                       st.lists(numbers, max_size=4))
    names = [k.name.split(".", 1)[1] for k in OrthoglideTable.keys if k.section == "table"] + ["bogus"]

    @settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(st.dictionaries(st.sampled_from(names), values, max_size=8), st.booleans())
    def check(change, from_base):
        t = {**BASE, **change} if from_base else change
        try:
            m = Machine.from_dict({"machine": {"kinematics": "orthoglide-table"}, "table": t})
        except MachineFileError as e:
            assert str(e)
            return
        k = m.kinematics
        assert all(a.range_deg[0] < a.range_deg[1] and a.velocity_deg_s > 0 for a in k.axes)
        X = np.zeros((1, k.n_coordinates))
        assert np.all(np.isfinite(k.tool_point(X)))
    check()


def test_the_3d_kinematics_keep_three_controlled_coordinates():
    for m in (Machine.default(), Machine.cartesian()):
        k = m.kinematics
        assert k.n_coordinates == 3 and k.coordinate_names == ("x", "y", "z")
        P = np.array([[1.0, -2.0, 3.0]])
        assert np.array_equal(k.tool_point(P), P)
        with pytest.raises(ValueError, match=r"\(N, 3\)"):
            k.ik([[0.0, 0.0, 0.0, 0.0, 0.0]])


def test_a_pose_whose_tool_point_no_leg_reaches_raises_naming_it():
    from orthoglide_cam.errors import UnreachableError
    k = table_machine("AC", rot=(0, 0, 0)).kinematics
    far = [0.0, 400.0, 0.0, 90.0, 0.0]           # A = 90 carries it to machine (0, 0, 400): beyond L
    assert not k.in_domain(far)[0]
    with pytest.raises(UnreachableError, match=r"1 point\(s\) outside the reachable domain, first at \[  0. 400.   0.  90.   0.\]"):
        k.ik([[0.0, 0.0, 0.0, 0.0, 0.0], far])
    assert k.reachability([far])[0] & K.OUTSIDE_IK_DOMAIN
