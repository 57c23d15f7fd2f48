"""Workspace octree: soundness of the cell classifier, volume convergence against Monte Carlo, the
prescribed cube, t-connectedness and the psi maps."""
import math

import numpy as np
import pytest

from orthoglide_cam import Machine
from orthoglide_cam.kinematics import orthoglide as kin
from orthoglide_cam.checks import workspace as W


@pytest.fixture(scope="module")
def proto():
    return Machine.default()


@pytest.fixture(scope="module")
def paper():
    return Machine.paper()


@pytest.fixture(scope="module")
def proto_ws(proto):
    return W.compute(proto)


@pytest.mark.parametrize("which", ["default", "paper"])
@pytest.mark.parametrize("psi", [True, False])
def test_classifier_never_contradicts_points_in_the_box(which, psi):
    """A box called INSIDE holds no unreachable point, a box called OUTSIDE no reachable one."""
    m = Machine.preset(which)
    limits = W.limits_of(m, psi)
    root, side = limits.root_box()
    rng = np.random.default_rng(1)
    checked = {W.INSIDE: 0, W.OUTSIDE: 0}
    for size in (60.0, 15.0, 4.0, 1.0):
        lo = root + rng.random((4000, 3)) * (side - size)
        status = W.classify_boxes(limits, lo, lo + size)
        for s in (W.INSIDE, W.OUTSIDE):
            boxes = lo[status == s]
            if not len(boxes):
                continue
            # corners, centres and random points of every such box
            u = np.concatenate([W._CHILD_OFFSETS, [[0.5, 0.5, 0.5]], rng.random((24, 3))])
            P = (boxes[:, None, :] + u[None] * size).reshape(-1, 3)
            ok = W.reachable(m, P, psi=psi)
            assert ok.all() if s == W.INSIDE else not ok.any(), (size, s)
            checked[s] += len(boxes)
    assert checked[W.INSIDE] > 100 and checked[W.OUTSIDE] > 100


def test_pointwise_test_matches_machine_reachability(proto):
    """Within the cube's frame our reachable() is Machine.reachability without the cube flag."""
    rng = np.random.default_rng(2)
    P = proto.cube_min - 80 + rng.random((200_000, 3)) * (proto.cube_max - proto.cube_min + 160)
    flags = proto.reachability(P, cube_tolerance_mm=0.0) & ~kin.OUTSIDE_CUBE
    ours = W.reachable(proto, P)
    # The only permitted difference: the far side of the parallel singularity, which the machine's
    # flags do not look at, and points within rounding of a bound.
    det = np.linalg.det(kin.inverse_jacobian(P[kin.in_ik_domain(P, proto.kinematics.leg_length_mm)], proto.kinematics.leg_length_mm))
    assert np.all(ours <= (flags == 0))
    far_side = np.zeros(len(P), bool)
    far_side[kin.in_ik_domain(P, proto.kinematics.leg_length_mm)] = det <= 0
    assert np.all(ours | (flags != 0) | far_side)


def test_volume_converges_over_three_levels_and_agrees_with_monte_carlo(proto, proto_ws):
    mc, mc_err = W.monte_carlo_volume(proto, 2_000_000, seed=3)
    last = proto_ws.levels[-3:]
    assert [lv.depth for lv in last] == [proto_ws.depth - 2, proto_ws.depth - 1, proto_ws.depth]
    for a, b in zip(last, last[1:]):
        # brackets [inside, inside + boundary] nest and the boundary volume about halves
        assert b.inside_mm3 >= a.inside_mm3 and b.inside_mm3 + b.boundary_mm3 <= a.inside_mm3 + a.boundary_mm3 + 1e-6
        assert 0.4 < b.boundary_mm3 / a.boundary_mm3 < 0.6
    for lv in last:
        assert abs(mc - lv.volume_mm3) <= lv.volume_error_mm3 + 4 * mc_err, lv
    assert proto_ws.volume_error_mm3 / proto_ws.volume_mm3 < 0.1
    # the workspace is much bigger than the 200 mm cube (8 dm^3)
    assert 1.8e7 > proto_ws.volume_mm3 > 1.5e7


def test_stroke_only_workspace_is_larger_and_octree_refines_only_boundary(proto, proto_ws):
    strokes = W.compute(proto, psi=False)
    mc, mc_err = W.monte_carlo_volume(proto, 1_000_000, psi=False, seed=4)
    assert abs(mc - strokes.volume_mm3) <= strokes.volume_error_mm3 + 4 * mc_err
    assert strokes.inside_mm3 + strokes.boundary_mm3 >= proto_ws.inside_mm3
    for a, b in zip(proto_ws.levels, proto_ws.levels[1:]):
        assert b.cells_classified == 8 * a.boundary_cells


def test_prototype_contains_its_200mm_cube_and_not_a_larger_one(proto):
    ok = W.contains_box(proto, proto.cube_min, proto.cube_max)
    assert ok.contained is True
    assert W.contains_box(proto, proto.cube_min - 1.0, proto.cube_max + 1.0).contained is False
    shifted = W.contains_box(proto, proto.cube_min + 3.0, proto.cube_max + 3.0)
    assert shifted.contained is False and shifted.outside_example_mm is not None
    # without the psi bounds the strokes alone still hold it, and are violated just past x = t1
    assert W.contains_box(proto, proto.cube_min, proto.cube_max, psi=False).contained is True
    assert W.contains_box(proto, proto.cube_min, proto.cube_max + [0.5, 0, 0], psi=False).contained is False


def test_largest_cube_brackets_the_prescribed_cube(proto, proto_ws):
    fit = W.largest_cube(proto_ws, proto)
    assert 200.0 - 1e-9 <= fit.side_mm <= fit.side_upper_mm < 215.0
    assert W.contains_box(proto, fit.cube_min_mm, fit.cube_max_mm).contained is True
    grid_only = W.largest_cube(proto_ws, refine=False)
    assert grid_only.side_mm <= fit.side_mm
    assert W.contains_box(proto, grid_only.cube_min_mm, grid_only.cube_max_mm).contained is True


def test_psi_extremes_over_the_cube_are_half_and_two_at_q2_q1(proto):
    e = W.cube_extremes(proto, tie_tolerance=1e-6)
    q1, q2 = proto.cube_max, proto.cube_min
    assert math.isclose(e.psi_max, 2.0, rel_tol=1e-9) and math.isclose(e.psi_min, 0.5, rel_tol=1e-9)
    assert any(np.allclose(p, q1) for p in e.psi_max_at_mm) and any(np.allclose(p, q2) for p in e.psi_max_at_mm)
    assert len(e.psi_min_at_mm) == 1 and np.allclose(e.psi_min_at_mm[0], q2)
    assert math.isclose(e.kappa_max, 4.0, rel_tol=1e-9) and np.allclose(e.kappa_max_at_mm[0], q2)
    # and no point of the cube leaves [0.5, 2]: proved over the whole cube, not sampled
    assert W.contains_box(proto, q2, q1).contained is True


def test_paper_bounds_give_a_different_cube_and_strokes(proto, paper):
    assert np.allclose(paper.cube_min, -123.336, atol=5e-4) and np.allclose(paper.cube_max, 76.664, atol=5e-4)
    assert np.allclose(paper.joint_min, 61.668, atol=5e-4) and not np.allclose(paper.joint_min, proto.joint_min)
    e = W.cube_extremes(paper, tie_tolerance=1e-6)
    assert math.isclose(e.psi_max, 3.0, rel_tol=1e-9) and math.isclose(e.psi_min, 3 / 7, rel_tol=1e-9)
    assert W.contains_box(paper, paper.cube_min, paper.cube_max).contained is True
    ws = W.compute(paper)
    assert ws.volume_mm3 > 1.5e7 and W.is_t_connected(ws)
    # the prototype's narrower psi bounds do not allow the paper design's cube
    assert W.contains_box(proto, paper.cube_min, paper.cube_max).contained is False


def test_workspace_is_one_singularity_free_region(proto_ws):
    c = W.connectivity(proto_ws)
    assert c.t_connected and c.regions == 1
    assert c.region_mm3[0] == pytest.approx(proto_ws.inside_mm3)


def test_connectivity_counts_two_separate_blobs(proto_ws):
    """Two cover pieces that do not touch are two regions (hand-built octree, same machinery)."""
    d = 4
    side = 16.0
    corners = np.array([[0, 0, 0], [1, 0, 0], [10, 10, 10], [11, 10, 10]], float)
    ws = W.Workspace("blobs", True, np.zeros(3), side, d, corners, np.full(4, d, np.int16),
                     np.array([[2.0, 0, 0]]), proto_ws.levels, proto_ws.limits)
    c = W.connectivity(ws)
    assert c.regions == 2 and not c.t_connected and c.region_mm3 == (2.0, 2.0)


def test_maps_on_planes(proto):
    mp = W.maps(proto, "z=0", n=101)
    assert mp.psi_max.shape == (101, 101) and mp.isotropic_on_plane
    i, j = np.unravel_index(np.nanargmin(np.abs(mp.u_mm[None, :]) + np.abs(mp.v_mm[:, None])), mp.psi_max.shape)
    assert mp.kappa[i, j] == pytest.approx(1.0, abs=0.02)
    # spot value of the reference page at (50, -30, 20)
    mp = W.maps(proto, ("z", 20.0), extent_mm=((50, 60), (-30, -20)), n=3)
    assert mp.psi_max[0, 0] == pytest.approx(1.1142, abs=5e-4)
    assert mp.kappa[0, 0] == pytest.approx(1.2580, abs=5e-4)
    assert mp.psi_min[0, 0] == pytest.approx(0.8857, abs=5e-4)
    # amplification along x is |J^-1 e_x|
    P = np.array([[50.0, -30.0, 20.0]])
    assert mp.amplification[0, 0] == pytest.approx(np.linalg.norm(proto.inverse_jacobian(P)[0][:, 0]))
    # the reachable mask is the pointwise test, and contains the cube's section
    mp = W.maps(proto, "x=-26.8", n=81)
    U, V = np.meshgrid(mp.u_mm, mp.v_mm)
    in_cube = ((U >= proto.cube_min[1]) & (U <= proto.cube_max[1]) & (V >= proto.cube_min[2]) & (V <= proto.cube_max[2]))
    assert np.all(mp.reachable[in_cube]) and np.all(mp.stroke_reachable >= mp.reachable)
    assert not mp.isotropic_on_plane


@pytest.mark.parametrize("bad", ["w=3", "z", "z=abc", "x=1=2"])
def test_bad_plane_rejected(bad):
    with pytest.raises(ValueError):
        W.parse_plane(bad)


def test_machine_file_with_short_strokes_does_not_hold_its_cube():
    """The prescribed-cube check fails when a machine file's strokes fall short of the cube."""
    short = Machine.from_dict({"joints": {"stroke_max_mm": 375.0}})
    c = W.contains_box(short, short.cube_min, short.cube_max)
    assert c.contained is False
    # the refuting cell lies in the cube, at a point whose joint overruns the shortened stroke
    p = c.outside_example_mm
    assert np.all(p >= short.cube_min) and np.all(p <= short.cube_max)
    assert short.ik(p).max() > 375.0 and not W.reachable(short, p)[0]
    ws = W.compute(short, resolution_mm=8.0)
    assert W.largest_cube(ws, short).side_mm < 200.0


def test_joint_offsets_shift_the_strokes_not_the_geometry(proto):
    """rho = p_i + r_i + offset: an offset of +5 mm with strokes moved by +5 mm is the same machine."""
    from dataclasses import replace
    moved = replace(proto, joint_offset_mm=np.full(3, 5.0), joint_min_mm=proto.joint_min + 5,
                    joint_max_mm=proto.joint_max + 5)
    a, b = W.compute(proto, resolution_mm=8.0), W.compute(moved, resolution_mm=8.0)
    assert a.volume_mm3 == pytest.approx(b.volume_mm3, rel=1e-9)
    rng = np.random.default_rng(5)
    P = proto.cube_centre + (rng.random((50_000, 3)) - 0.5) * 400
    assert np.array_equal(W.reachable(proto, P), W.reachable(moved, P))


def test_coarse_grid_is_all_of_inside_and_any_of_cover(proto_ws, monkeypatch):
    """Past GRID_MAX_DEPTH the voxel grids coarsen soundly: a coarse voxel is inside only when
    every fine cell in it is, and in the cover when any is."""
    fine_in, fine_cover = proto_ws.grid(False), proto_ws.grid(True)
    monkeypatch.setattr(W, "GRID_MAX_DEPTH", proto_ws.depth - 2)
    coarse_in, coarse_cover = proto_ws.grid(False), proto_ws.grid(True)
    n = coarse_in.shape[0]
    def blocks(g):
        return g.reshape(n, 4, n, 4, n, 4)
    assert np.array_equal(coarse_in, blocks(fine_in).all(axis=(1, 3, 5)))
    assert np.array_equal(coarse_cover, blocks(fine_cover).any(axis=(1, 3, 5)))
    assert proto_ws.grid_cell_mm == pytest.approx(4 * proto_ws.cell_mm)
    fit = W.largest_cube(proto_ws, refine=False)
    assert W.contains_box(Machine.default(), fit.cube_min_mm, fit.cube_max_mm).contained is True


def test_joint_rate_amplification_along_the_diagonal_peaks_at_q2(proto):
    """|J^-1 u| <= 1/psi_min everywhere, and along the diagonal at Q2 the bound is met: 1/0.5."""
    e = W.cube_extremes(proto, direction=(1.0, 1.0, 1.0))
    assert e.amplification_max == pytest.approx(2.0, rel=1e-9)
    assert np.allclose(e.direction, np.full(3, 1 / np.sqrt(3)))
    ex = W.cube_extremes(proto, direction=(1.0, 0.0, 0.0))
    assert 1.0 < ex.amplification_max < 2.0
