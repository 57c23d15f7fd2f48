"""Where a part on the rotary table can be machined (table_reach): the largest part-frame cube
about program zero inside the workspace cube, by hand and against sampled points, and the table's
section of the machine page."""
from pathlib import Path

import numpy as np
import pytest

from orthoglide_cam import Machine
from orthoglide_cam.report import machine_page as MP
from orthoglide_cam.checks import table_reach as T

SAMPLE = Path(__file__).resolve().parent.parent / "samples" / "machine-5axis.toml"


@pytest.fixture(scope="module")
def m():
    return Machine.from_toml(SAMPLE)


def test_affine_map_is_the_kinematics_tool_point(m):
    kin = m.kinematics
    rng = np.random.default_rng(3)
    for angles in ([0.0, 0.0], [37.0, -120.0], [110.0, 45.0]):
        M, q = T.affine_map(kin, angles)
        p = rng.uniform(-80, 80, (50, 3))
        X = np.hstack([p, np.tile(angles, (50, 1))])
        np.testing.assert_allclose(p @ M.T + q, kin.tool_point(X), atol=1e-10)
        np.testing.assert_allclose(M.T @ M, np.eye(3), atol=1e-12)     # a rotation


def test_half_sides_by_hand(m):
    lo, hi = m.cube_min, m.cube_max      # [-126.795, 73.205] on every axis
    k = m.kinematics
    # every angle 0: program zero at (-26.795, -26.795, -36.795): 90 mm above the cube's floor
    assert T.centred_cube_half_side(k, [0.0, 0.0], lo, hi) == pytest.approx(90.0, abs=1e-3)
    # A = 90: the 55 mm from the A axis (25 below the face + 30 above it) turns from +z to -y:
    # program zero at (-26.795, -81.795, -91.795), 35 mm above the floor, 45 mm from -y
    M, q = T.affine_map(k, [90.0, 0.0])
    np.testing.assert_allclose(q, [-26.795, -81.795, -91.795], atol=1e-3)
    assert T.centred_cube_half_side(k, [90.0, 0.0], lo, hi) == pytest.approx(35.0, abs=1e-3)
    # program zero outside the cube: the distance, negative (z 113.205 against the top, 73.205)
    far = T.centred_cube_half_side(k, [0.0, 0.0], lo, hi, centre=(0.0, 0.0, 150.0))
    assert far == pytest.approx(-40.0, abs=1e-3)


@pytest.mark.parametrize("angles", [[0.0, 0.0], [-30.0, 10.0], [45.0, 45.0], [110.0, -200.0]])
def test_half_side_is_tight_against_sampled_points(m, angles):
    """Every point of the box +-h maps inside the cube; a box 0.1 % larger has a corner outside."""
    k = m.kinematics
    h = T.centred_cube_half_side(k, angles, m.cube_min, m.cube_max)
    assert h > 0
    rng = np.random.default_rng(7)
    p = np.vstack([rng.uniform(-h, h, (2000, 3)), h * T.SIGNS])
    X = np.hstack([p, np.tile(angles, (len(p), 1))])
    Q = k.tool_point(X)
    assert np.all(Q >= m.cube_min - 1e-9) and np.all(Q <= m.cube_max + 1e-9)
    X = np.hstack([1.001 * h * T.SIGNS, np.tile(angles, (8, 1))])
    Q = k.tool_point(X)
    assert np.any((Q < m.cube_min) | (Q > m.cube_max))


def test_every_orientation_is_the_smallest_sampled_one(m):
    rows = dict(T.orientation_rows(m))
    text = rows["at every orientation of the travel"]
    samples = T.travel_samples(m.kinematics)
    assert samples[:, 0].min() == -30.0 and samples[:, 0].max() == 110.0
    assert samples[:, 1].min() == 0.0 and samples[:, 1].max() == 360.0    # C: one turn is enough
    hs = [T.centred_cube_half_side(m.kinematics, a, m.cube_min, m.cube_max) for a in samples]
    assert f"+-{min(hs):.2f} mm" in text and f"{len(samples)} orientations" in text
    assert min(hs) <= T.centred_cube_half_side(m.kinematics, [110.0, 0.0], m.cube_min, m.cube_max)


def test_sections_hold_program_zero_and_shrink_to_the_common_region(m):
    u, axes, named, common = T.part_sections(m, 1, n=41)
    assert axes == [0, 2]
    i0 = int(np.argmin(np.abs(u)))
    assert common[i0, i0] and all(g[i0, i0] for _, g in named)
    for _, g in named:
        assert np.all(g[common])            # the common region lies in every named one
    assert common.sum() < min(g.sum() for _, g in named)


def test_machine_page_of_a_table_machine(m, tmp_path):
    path = MP.write_machine_report(m, tmp_path / "m5.html", resolution_mm=16.0, monte_carlo_points=0,
                                   planes=["z=0"])
    text = path.read_text()
    assert "The rotary table (paper section 4)" in text
    assert "travel -30 .. 110 deg; 90 deg/s, 900 deg/s^2" in text
    assert "at every orientation of the travel" in text
    assert "part-frame regions inside the cube" in text
    # the octree analysis is of the machine under the table: its three strokes
    assert "kinematics</td><td>orthoglide</td>" in text.replace("\n", "")
