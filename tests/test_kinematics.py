"""Kinematics against the reference page (../shared/reference/orthoglide-kinematics.md)."""
import numpy as np
import pytest

from orthoglide_cam import Machine
from orthoglide_cam.kinematics import orthoglide as kin

M = Machine.default()
L = M.kinematics.leg_length_mm

SPOT = [  # P, rho, psi (descending), kappa — the reference page's spot values (3-4 decimals)
    ((0, 0, 0), (310.583, 310.583, 310.583), (1, 1, 1), 1.0),
    ((73.205, 73.205, 73.205), (366.025,) * 3, (2.0, 0.8, 0.8), 2.5),
    ((-126.795,) * 3, (126.795,) * 3, (2.0, 2.0, 0.5), 4.0),
    ((73.205, 0, 0), (383.788, 301.832, 301.832), (1.1861, 1.0000, 0.8431), 1.4068),
    ((50, -30, 20), (358.483, 275.879, 325.060), (1.1142, 0.9996, 0.8857), 1.2580),
]


def cube_grid(m, n):
    g = np.linspace(0, 1, n)
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    return m.cube_min + np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1) * (m.cube_max - m.cube_min)


@pytest.mark.parametrize("P,rho,psi,kappa", SPOT)
def test_spot_values(P, rho, psi, kappa):
    P = np.array([P], float)
    assert np.allclose(M.ik(P)[0], rho, atol=1e-3)
    # The page rounds Q1/Q2 to 3 decimals, which moves psi by ~2e-6.
    assert np.allclose(M.velocity_factors(P)[0], psi, atol=6e-5)
    assert np.isclose(M.condition_number(P)[0], kappa, atol=6e-5)


def test_exact_vertices_hit_the_bounds():
    d = M.kinematics.design
    q1, q2 = np.full((1, 3), d.t1_mm), np.full((1, 3), d.t2_mm)
    assert np.allclose(M.velocity_factors(q1)[0], [2.0, 0.8, 0.8], atol=1e-9)
    assert np.allclose(M.velocity_factors(q2)[0], [2.0, 2.0, 0.5], atol=1e-12)
    assert np.isclose(M.condition_number(q2)[0], 4.0, atol=1e-12)


def test_isotropic_point_identity_jacobian():
    J = M.jacobian(np.zeros((1, 3)))[0]
    assert np.allclose(J, np.eye(3), atol=1e-15)
    assert np.allclose(M.inverse_jacobian(np.zeros((1, 3)))[0], np.eye(3), atol=1e-15)


def test_round_trip_dense_grid():
    P = cube_grid(M, 61)                    # 226,981 points, faces and vertices included
    err = np.abs(M.fk(M.ik(P)) - P).max()
    assert err <= 1e-9


def test_round_trip_with_joint_offsets():
    m = Machine.from_dict({"joints": {"offset_mm": [5.0, -3.0, 1.5]}})
    P = cube_grid(m, 11)
    assert np.abs(m.fk(m.ik(P)) - P).max() <= 1e-9
    assert np.allclose(m.ik(np.zeros((1, 3)))[0], L + np.array([5.0, -3.0, 1.5]))


def test_inverse_jacobian_matches_finite_differences():
    rng = np.random.default_rng(1)
    P = M.cube_min + rng.random((500, 3)) * (M.cube_max - M.cube_min)
    h = 1e-5
    fd = np.stack([(kin.ik(P + h * e, L) - kin.ik(P - h * e, L)) / (2 * h) for e in np.eye(3)], axis=2)
    assert np.abs(fd - M.inverse_jacobian(P)).max() < 1e-8


def test_jacobian_is_a_inverse_b():
    rng = np.random.default_rng(2)
    P = M.cube_min + rng.random((50, 3)) * (M.cube_max - M.cube_min)
    A, B = kin.parallel_jacobian(P, L), kin.serial_jacobian(P, L)
    assert np.allclose(np.linalg.solve(A, B), M.jacobian(P), atol=1e-12)
    assert np.allclose(np.linalg.solve(B, A), M.inverse_jacobian(P), atol=1e-12)


def test_joint_path_derivatives_match_finite_differences():
    # A helix through the cube: P(s) analytic, rho(s) differentiated numerically.
    s = np.linspace(0, 3, 400)
    def path(s):
        return np.stack([60 * np.cos(s) - 20, 50 * np.sin(s) - 30, 10 * s - 60], 1)
    dP = np.stack([-60 * np.sin(s), 50 * np.cos(s), 10 + 0 * s], 1)
    ddP = np.stack([-60 * np.cos(s), -50 * np.sin(s), 0 * s], 1)
    rho, d1, d2 = M.joint_path(path(s), dP, ddP)
    h = 1e-4
    fd1 = (M.ik(path(s + h)) - M.ik(path(s - h))) / (2 * h)
    fd2 = (M.ik(path(s + h)) - 2 * M.ik(path(s)) + M.ik(path(s - h))) / h**2
    assert np.allclose(rho, M.ik(path(s)), atol=1e-12)
    assert np.abs(d1 - fd1).max() < 1e-6
    assert np.abs(d2 - fd2).max() < 1e-3
    # and rho' = J^-1 P'
    assert np.allclose(d1, np.einsum("nij,nj->ni", M.inverse_jacobian(path(s)), dP), atol=1e-12)


@pytest.mark.parametrize("machine,lo,hi", [(Machine.default(), 0.5, 2.0),
                                           (Machine.paper(), 3 / 7, 3.0)])
def test_psi_within_bounds_over_cube(machine, lo, hi):
    psi = machine.velocity_factors(cube_grid(machine, 41))
    assert psi[:, 2].min() >= lo * (1 - 1e-9) and np.isclose(psi[:, 2].min(), lo, rtol=1e-9)
    assert psi[:, 0].max() <= hi * (1 + 1e-12) and np.isclose(psi[:, 0].max(), hi, rtol=1e-12)
    assert np.all(np.diff(psi, axis=1) <= 1e-12)          # descending


def test_psi_agrees_with_svd():
    rng = np.random.default_rng(3)
    P = M.cube_min + rng.random((20000, 3)) * (M.cube_max - M.cube_min)
    svd = np.linalg.svd(M.jacobian(P), compute_uv=False)
    assert np.abs(M.velocity_factors(P) - svd).max() < 1e-10
    assert np.allclose(M.condition_number(P), svd[:, 0] / svd[:, 2], rtol=1e-10)


def test_mirror_assembly_never_returned():
    # At rho = (L, L, L) the mirror root is 207.055 (1,1,1); we must return the isotropic point.
    assert np.allclose(M.fk(np.full((1, 3), L))[0], 0.0, atol=1e-12)
    rng = np.random.default_rng(4)
    P = M.cube_min + rng.random((20000, 3)) * (M.cube_max - M.cube_min)
    back = M.fk(M.ik(P))
    assert np.abs(back - P).max() < 1e-9
    # every returned point is in the working mode: carriages beyond P along their axes
    rho = M.ik(back)
    assert np.all(rho - back > 0)


def test_unreachable_reported_per_point_not_nan():
    P = np.array([[0, 0, 0], [0, 400, 0], [0, 0, 0], [300, 300, 0]], float)
    flags = M.reachability(P)
    assert flags[0] == 0 and flags[2] == 0
    assert flags[1] & kin.OUTSIDE_IK_DOMAIN and flags[3] & kin.OUTSIDE_IK_DOMAIN
    from orthoglide_cam import UnreachableError
    with pytest.raises(UnreachableError) as e:
        M.ik(P)
    assert list(e.value.indices) == [1, 3]
    # stroke / cube / psi flags
    f = M.reachability(np.array([[80.0, 0, 0], [-130.0, -130.0, -130.0]]))
    assert f[0] & kin.OUTSIDE_CUBE and f[0] & kin.OUTSIDE_STROKE
    assert f[1] & kin.OUTSIDE_CUBE and f[1] & kin.PSI_OUT_OF_BOUNDS and f[1] & kin.OUTSIDE_STROKE


def test_singularity_distances():
    d_serial = kin.serial_singularity_distance(np.zeros((1, 3)), L)
    assert np.isclose(d_serial[0], L)
    P = cube_grid(M, 11)
    assert np.all(kin.serial_singularity_distance(P, L) > 100)   # far from the cube
    assert np.all(kin.parallel_singularity_distance(P, L) > 50)
    idx = kin.parallel_singularity_index(P, L)
    assert np.all((idx > 0) & (idx <= 1 + 1e-12))
    assert np.isclose(kin.parallel_singularity_index(np.zeros((1, 3)), L)[0], 1.0)
    # On the diagonal the legs become coplanar at t = -L / sqrt(3) (det A = 0). The nearest
    # singular point is at most that far, and the first-order estimate shrinks to zero there.
    t_sing = -L / np.sqrt(3)
    ts = np.array([-130.0, -150.0, -170.0, -178.0])
    est = kin.parallel_singularity_distance(np.stack([ts] * 3, 1), L)
    assert np.all(est <= (ts - t_sing) * np.sqrt(3) * 1.05)
    assert np.all(np.diff(est) < 0) and est[-1] < 3.0
    assert abs(kin.parallel_singularity_index(np.full((1, 3), t_sing + 1e-9), L)[0]) < 1e-3


def test_psi_accurate_where_two_factors_coincide():
    # Q2 has psi_1 = psi_2: the characteristic-cubic route loses ~sqrt(eps) there, ours must not.
    for lo, hi in [(0.5, 2.0), (1 / 3, 3.0), (0.05, 19.0)]:
        m = Machine.from_design(200, (lo, hi))
        P = np.array([m.cube_min, m.cube_max, m.cube_min + [0, 1e-6, 0]])
        svd = np.linalg.svd(m.jacobian(P), compute_uv=False)
        assert np.abs(m.velocity_factors(P) - svd).max() <= 1e-12 * hi


def test_near_singular_points_stay_finite_and_are_flagged():
    # Approach the serial singularity of leg 1 (p_y^2 + p_z^2 -> L^2) from inside the domain.
    gaps = np.array([1.0, 1e-3, 1e-6, 1e-9])
    r = L - gaps
    P = np.stack([np.zeros_like(r), r / np.sqrt(2), r / np.sqrt(2)], 1)
    assert np.all(kin.in_ik_domain(P, L))
    psi = M.velocity_factors(P)
    rates = np.einsum("nij,j->ni", M.inverse_jacobian(P), [0.0, 1.0, 0.0])
    assert np.all(np.isfinite(psi)) and np.all(np.isfinite(rates))
    # these points are near a parallel singularity too: psi_1 matches the SVD, even at 1e16
    svd = 1.0 / np.linalg.svd(M.inverse_jacobian(P), compute_uv=False)[:, ::-1]
    assert np.allclose(psi, svd, rtol=2e-4)
    assert np.all(np.diff(psi[:, 2]) < 0)                 # psi_3 -> 0: joint 1 races
    assert np.all(M.reachability(P) & kin.PSI_OUT_OF_BOUNDS)
    # just past it: flagged, and never a NaN handed on
    past = np.array([[0.0, (L + 1e-3) / np.sqrt(2), (L + 1e-3) / np.sqrt(2)]])
    assert np.all(M.reachability(past) & kin.OUTSIDE_IK_DOMAIN)
    # and at the cube's faces psi stays inside the bounds (to rounding)
    face = np.array([[M.cube_max[0], 0, 0], [M.cube_min[0], M.cube_min[1], 0], [0, 0, M.cube_min[2]]])
    assert np.all(M.reachability(face) == 0)


def test_the_compiled_joint_acceleration_is_the_numpy_one_bit_for_bit():
    """``Orthoglide.joint_acceleration(compiled=True)`` (orthoglide_kernels, numba) against its
    numpy form (``joint_path``'s rho' and rho'' with sdot and sddot) on 200,000 random points of
    the cube with random path derivatives and speeds: the same bits, the jerk filter's width
    search reading millions of them a plan. The Cartesian machine keeps the numpy form."""
    rng = np.random.default_rng(11)
    n = 200_000
    P = M.cube_min + rng.random((n, 3)) * (M.cube_max - M.cube_min)
    dP = rng.normal(size=(n, 3))
    dP /= np.linalg.norm(dP, axis=1, keepdims=True)
    ddP = rng.normal(size=(n, 3)) * rng.choice([0.0, 0.1, 30.0], n)[:, None]
    sd, sdd = rng.uniform(0, 1000, n), rng.uniform(-1e4, 1e4, n)
    k = M.kinematics
    ref = k.joint_acceleration(P, dP, ddP, sd, sdd)
    _, r1, r2 = M.joint_path(P, dP, ddP)
    np.testing.assert_array_equal(ref, r2 * (sd * sd)[:, None] + r1 * sdd[:, None])
    np.testing.assert_array_equal(k.joint_acceleration(P, dP, ddP, sd, sdd, compiled=True), ref)
    C = Machine.cartesian()
    np.testing.assert_array_equal(C.kinematics.joint_acceleration(P, dP, ddP, sd, sdd, compiled=True), ddP * (sd * sd)[:, None] + dP * sdd[:, None])


def test_the_compiled_joint_path_is_the_numpy_one_bit_for_bit():
    """``Orthoglide.compiled_joint_path`` (orthoglide_kernels, numba: TOPP-RA's windows read
    every gridpoint's) against its numpy form: rho with the joint offsets, rho' and rho'', the
    same bits on 200,000 random points of the cube with random path derivatives."""
    rng = np.random.default_rng(12)
    n = 200_000
    P = M.cube_min + rng.random((n, 3)) * (M.cube_max - M.cube_min)
    dP = rng.normal(size=(n, 3))
    ddP = rng.normal(size=(n, 3)) * rng.choice([0.0, 0.1, 30.0], n)[:, None]
    for a, b in zip(M.joint_path(P, dP, ddP, compiled=True), M.joint_path(P, dP, ddP)):
        np.testing.assert_array_equal(a, b)
    C = Machine.cartesian()           # no kernel: the member is joint_path itself
    for a, b in zip(C.joint_path(P, dP, ddP, compiled=True), C.joint_path(P, dP, ddP)):
        np.testing.assert_array_equal(a, b)


def test_the_compiled_inverse_kinematics_is_the_numpy_one_bit_for_bit():
    """``Orthoglide.compiled_ik`` (orthoglide_kernels, numba: the setpoint writers' and the
    stream check's millions of points) against ``ik``: the same bits on 200,000 random points of
    the cube, joint offsets included; a point outside the domain raises as ``ik`` does; a machine
    without a kernel gives ``ik`` itself."""
    from orthoglide_cam import UnreachableError
    rng = np.random.default_rng(13)
    P = M.cube_min + rng.random((200_000, 3)) * (M.cube_max - M.cube_min)
    for machine in (M, Machine.from_dict({"joints": {"offset_mm": [10.0, -3.0, 0.5]}})):
        k = machine.kinematics
        np.testing.assert_array_equal(k.compiled_ik(P), k.ik(P))
        far = np.vstack([P[:5], [[0.0, 0.0, 2.0 * k.leg_length_mm]]])
        with pytest.raises(UnreachableError) as compiled:
            k.compiled_ik(far)
        with pytest.raises(UnreachableError) as numpy_form:
            k.ik(far)
        assert str(compiled.value) == str(numpy_form.value)
    C = Machine.cartesian().kinematics
    np.testing.assert_array_equal(C.compiled_ik(P), C.ik(P))
