"""Random machine files: the only outcomes allowed are a Machine or a MachineFileError."""
import math

import pytest

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from orthoglide_cam import Machine, MachineFileError

numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**6),
                    st.floats(-1e4, 1e4))
values = st.one_of(numbers, st.text(max_size=5), st.booleans(),
                   st.lists(numbers, max_size=4), st.lists(st.text(max_size=3), max_size=3))
KEYS = {
    "machine": ["name", "preset"],
    "design": ["cube_side_mm", "psi_bounds", "leg_length_mm", "bogus"],
    "joints": ["stroke_min_mm", "stroke_max_mm", "velocity_mm_s", "acceleration_mm_s2",
               "jerk_mm_s3", "offset_mm"],
    "program": ["origin_mm", "rotation_deg", "tool_axis"],
    "planning": ["servo_rate_hz", "blend_tolerance_mm", "cartesian_acceleration_mm_s2",
                 "max_ramp_angle_deg"],
    "stock": ["box_mm"],
    "nonsense": ["x"],
}


@st.composite
def machine_dicts(draw):
    d = {}
    for sec in draw(st.lists(st.sampled_from(sorted(KEYS)), max_size=4, unique=True)):
        d[sec] = {k: draw(values) for k in draw(st.lists(st.sampled_from(KEYS[sec]), max_size=3, unique=True))}
    if draw(st.booleans()):
        d["tools"] = draw(st.lists(st.dictionaries(
            st.sampled_from(["number", "shape", "diameter_mm", "corner_radius_mm", "oops"]),
            st.one_of(values, st.sampled_from(["flat", "ball", "bull", "vee"])), max_size=4), max_size=2))
    return d


def _check(m):
    assert isinstance(m, Machine)
    assert math.isfinite(m.kinematics.leg_length_mm) and m.kinematics.leg_length_mm > 0
    assert np.all(m.joint_min < m.joint_max)
    assert np.all(np.isfinite(m.ik(m.cube_centre[None, :])))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(machine_dicts())
def test_random_machine_dicts(d):
    try:
        m = Machine.from_dict(d)
    except MachineFileError as e:
        assert str(e)
        return
    _check(m)


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_as_machine_file(tmp_path_factory, data):
    f = tmp_path_factory.mktemp("m") / "m.toml"
    f.write_bytes(data)
    try:
        m = Machine.from_toml(f)
    except MachineFileError as e:
        assert str(f) in str(e)
        return
    _check(m)


@settings(max_examples=200, deadline=None)
@given(st.floats(1e-3, 1e4), st.floats(0.01, 0.99), st.floats(1.01, 100))
def test_random_designs(side, lo, hi):
    try:
        m = Machine.from_design(side, (lo, hi))
    except MachineFileError:
        return
    _check(m)
    psi_lo, psi_hi = m.psi_range_over_cube(n=9)
    assert psi_lo >= lo * (1 - 1e-6) and psi_hi <= hi * (1 + 1e-6)


@pytest.mark.nightly
@settings(max_examples=20000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(machine_dicts())
def test_random_machine_dicts_nightly(d):
    test_random_machine_dicts.hypothesis.inner_test(d)
