"""Machine model: the reference page's design table, TOML loading and its errors."""
import math
import re

import numpy as np
import pytest

from orthoglide_cam import Machine, MachineFileError, derive_design

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def test_prototype_design_table():
    m = Machine.default()
    assert math.isclose(m.kinematics.leg_length_mm, 300 * (math.sqrt(6) - math.sqrt(2)), rel_tol=1e-12)
    assert np.allclose(m.kinematics.leg_length_mm, 310.583, atol=5e-4)
    assert np.allclose(m.cube_min, -126.795, atol=5e-4) and np.allclose(m.cube_max, 73.205, atol=5e-4)
    assert np.allclose(m.joint_min, 126.795, atol=5e-4) and np.allclose(m.joint_max, 383.788, atol=5e-4)
    assert np.allclose(m.cube_centre, -26.795, atol=5e-4)
    lo, hi = m.psi_range_over_cube()
    assert math.isclose(lo, 0.5, abs_tol=5e-4) and math.isclose(hi, 2.0, abs_tol=5e-4)


def test_paper_design_table():
    m = Machine.paper()
    assert np.isclose(m.kinematics.leg_length_mm, 254.265, atol=5e-4)
    assert np.allclose(m.cube_min, -123.336, atol=5e-4) and np.allclose(m.cube_max, 76.664, atol=5e-4)
    assert np.allclose(m.joint_min, 61.668, atol=5e-4)
    # The reference table prints 330.917; its own rule (rho_max at (t1, 0, 0), i.e. t1 + L)
    # gives 76.664 + 254.265 = 330.928, which is what we derive. The printed figure is 0.011 mm
    # low; we keep to the rule and hold the table to 0.02 mm.
    assert np.allclose(m.joint_max, m.kinematics.design.t1_mm + m.kinematics.leg_length_mm, atol=1e-9)
    assert np.allclose(m.joint_max, 330.917, atol=0.02)
    lo, hi = m.psi_range_over_cube()
    assert math.isclose(lo, 0.4286, abs_tol=5e-5) and math.isclose(hi, 3.0, abs_tol=5e-4)


def test_joint_range_covers_whole_cube_not_only_diagonal():
    m = Machine.default()
    g = np.linspace(0, 1, 31)
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    P = m.cube_min + np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1) * 200
    rho = m.ik(P)
    assert np.isclose(rho.min(), m.joint_min[0], atol=1e-9)
    assert np.isclose(rho.max(), m.joint_max[0], atol=1e-9)
    # rho_max is at (t1, 0, 0), beyond the diagonal vertex Q1 (366.025)
    assert np.isclose(m.ik(np.array([[m.kinematics.design.t1_mm, 0, 0]]))[0, 0], m.joint_max[0])
    assert m.ik(np.full((1, 3), m.kinematics.design.t1_mm))[0, 0] < m.joint_max[0] - 17


def test_design_scales_with_cube_side():
    a, b = derive_design(200, (0.5, 2)), derive_design(100, (0.5, 2))
    assert np.isclose(a.leg_length_mm, 2 * b.leg_length_mm)
    assert np.isclose(a.t2_mm, 2 * b.t2_mm)


@pytest.mark.parametrize("side,bounds", [(200, (2, 0.5)), (200, (0.5, 0.9)), (-5, (0.5, 2)),
                                         (200, (0, 2)), (float("nan"), (0.5, 2))])
def test_impossible_design_rejected(side, bounds):
    with pytest.raises(MachineFileError):
        derive_design(side, bounds)


def test_example_machine_file_loads():
    m = Machine.from_toml(ROOT / "samples" / "machine-example.toml")
    d = Machine.default()
    assert np.isclose(m.kinematics.leg_length_mm, d.kinematics.leg_length_mm)
    assert set(m.tools) == {1, 2, 3, 4}
    assert m.tools[3].shape == "bull" and m.tools[3].corner_radius_mm == 1.0
    assert not m.limits_assumed


def test_program_frame(tmp_path):
    f = tmp_path / "m.toml"
    f.write_text('[program]\norigin_mm = [10, 20, -30]\nrotation_deg = [0, 0, 90]\n'
                 '[[tools]]\nnumber = 5\ndiameter_mm = 4\ngauge_length_mm = 50\n')
    m = Machine.from_toml(f)
    P = m.to_machine(np.array([[1.0, 0, 0]]), m.gauge_length(5))
    assert np.allclose(P, [[10, 21, 20]])
    assert np.allclose(m.to_program(P, 50.0), [[1, 0, 0]])
    # default origin is the cube centre, gauge 0 puts P at the tip
    d = Machine.default()
    assert np.allclose(d.to_machine(np.zeros((1, 3)), d.gauge_length(None)), d.cube_centre)


@pytest.mark.parametrize("text,needle", [
    ("[joints]\nvelocity_mm_s = 'fast'\n", "joints.velocity_mm_s"),
    ("[joints]\nvelocity_mm_s = [1, 2]\n", "joints.velocity_mm_s"),
    ("[joints]\nacceleration_mm_s2 = [1000, 0, 1000]\n", "joints.acceleration_mm_s2"),
    ("[joints]\nvelocity_mm_s = -3\n", "joints.velocity_mm_s"),
    ("[design]\npsi_bounds = [2.0, 0.5]\n", "psi bounds"),
    ("[design]\nleg_length_mm = 150\n", "cannot reach"),
    ("[design]\ncube_side = 200\n", "design.cube_side"),
    ("[desing]\n", "unknown section"),
    ("[[tools]]\nshape = 'flat'\n", "number"),
    ("[[tools]]\nnumber = 1\nshape = 'spoon'\n", "shape"),
    ("[[tools]]\nnumber = 1\ndiameter_mm = 0\n", "diameter_mm"),
    ("[joints]\nstroke_min_mm = 400\n", "stroke"),
    ("[planning]\nservo_rate_hz = 0\n", "servo_rate_hz"),
    ("this is = = not toml", "TOML"),
])
def test_bad_machine_file_names_key_and_file(tmp_path, text, needle):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(MachineFileError) as e:
        Machine.from_toml(f)
    assert needle in str(e.value)
    assert str(f) in str(e.value)


def test_missing_and_binary_machine_file(tmp_path):
    with pytest.raises(MachineFileError, match="cannot read"):
        Machine.from_toml(tmp_path / "nope.toml")
    f = tmp_path / "bin.toml"
    f.write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(MachineFileError, match="UTF-8"):
        Machine.from_toml(f)


@pytest.mark.parametrize("side,bounds,needle", [
    (2.1e154, (0.5, 2.0), "cube side must be a positive number of mm up to 100000"),
    (200.0, (0.5, 1e300), "psi bounds must satisfy 0.01 <= low < 1 < high <= 100"),
    (200.0, (1e-300, 2.0), "psi bounds must satisfy"),
    (200.0, (0.999999999, 1.0000001), "needs 1.333e+11 mm legs"),
])
def test_designs_beyond_any_machine_are_machine_file_errors(side, bounds, needle):
    """Found by the nightly fuzz: such values overflowed into NaN strokes, or an OverflowError."""
    with pytest.raises(MachineFileError, match=re.escape(needle)):
        Machine.from_design(side, bounds)


def _documented_keys(text: str) -> set[str]:
    """section.key for every key the example file sets or shows commented out."""
    out, section = set(), None
    for line in text.splitlines():
        m = re.match(r"\s*\[\[?([a-z_]+)\]\]?\s*$", line)
        if m:
            section = m.group(1)
            continue
        m = re.match(r"\s*#?\s*([a-z_0-9]+)\s*=", line)
        if m and section:
            out.add(f"{section}.{m.group(1)}")
    return out


def test_every_schema_key_is_documented_in_the_example_file():
    from orthoglide_cam.machine import Tool, machine_keys
    documented = _documented_keys((ROOT / "samples" / "machine-example.toml").read_text())
    keys, _ = machine_keys()
    missing = [k.name for k in keys if k.name != "tools" and k.name not in documented]
    missing += [f"tools.{f}" for f in Tool.__dataclass_fields__ if f"tools.{f}" not in documented]
    assert not missing, f"keys not shown in samples/machine-example.toml: {missing}"
    assert any(k.name == "machine.kinematics" for k in keys)


def test_readme_key_table_is_the_schema():
    from orthoglide_cam.machine import keys_markdown
    assert keys_markdown() in (ROOT / "docs" / "reference.md").read_text()


def test_every_key_has_one_declaration_and_a_doc():
    from orthoglide_cam.machine import machine_keys
    keys, _ = machine_keys()
    names = [k.name for k in keys]
    assert len(names) == len(set(names))
    assert all(k.doc for k in keys)
