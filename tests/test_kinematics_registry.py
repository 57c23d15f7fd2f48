"""A new kinematics is one module and one registry entry: a toy one, defined here, is registered,
chosen by a machine file (with a key of its own) and runs a program through run_job."""
import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import pytest

from orthoglide_cam import Machine, MachineFileError
from orthoglide_cam import kinematics as K
from orthoglide_cam.job import JobOptions, run_job
from orthoglide_cam.machine import keys_markdown, machine_keys
from orthoglide_cam.schema import NUMBER, Key


@dataclass(frozen=True)
class GearedCartesian(K.Kinematics):
    """A PPP machine whose joints count screw travel: rho = ratio (P - home). J^-1 = ratio I, so
    psi = 1 / ratio everywhere and a tool speed of v / ratio drives a joint at v."""
    ratio: float
    home_mm: np.ndarray
    cube_min: np.ndarray
    cube_max: np.ndarray
    joint_offset_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))

    name: ClassVar[str] = "geared"
    joint_names: ClassVar[tuple] = ("screw_x", "screw_y", "screw_z")
    joint_units: ClassVar[tuple] = ("mm", "mm", "mm")
    keys: ClassVar[tuple] = (Key("design.gear_ratio", NUMBER, "screw travel per mm of tool travel",
                                 default=1.0),)

    @classmethod
    def from_config(cls, values, given, preset):
        return cls(values["design.gear_ratio"], np.zeros(3), np.asarray(preset.cube_min, float),
                   np.asarray(preset.cube_max, float))

    @property
    def joint_min_mm(self):
        return self.ratio * (self.cube_min - self.home_mm)

    @property
    def joint_max_mm(self):
        return self.ratio * (self.cube_max - self.home_mm)

    @property
    def speed_bound_factor(self):
        return 1.0 / self.ratio

    def in_domain(self, P):
        return np.ones(len(K.points(P)), bool)

    def joints_of(self, P):
        return self.ratio * (K.points(P) - self.home_mm)

    def assembles(self, R):
        return np.ones(len(np.atleast_2d(R)), bool)

    def points_of(self, R):
        return np.atleast_2d(R) / self.ratio + self.home_mm

    def inverse_jacobian(self, P):
        return np.broadcast_to(self.ratio * np.eye(3), (len(K.points(P)), 3, 3)).copy()

    def joint_path(self, P, dP, ddP):
        return self.joints_of(P), self.ratio * K.points(dP), self.ratio * K.points(ddP)

    def velocity_factors(self, P):
        return np.full((len(K.points(P)), 3), 1.0 / self.ratio)


@pytest.fixture
def geared():
    K.register(GearedCartesian)
    yield GearedCartesian
    del K.REGISTRY["geared"]


def test_registered_kinematics_runs_a_program(tmp_path, geared):
    f = tmp_path / "m.toml"
    f.write_text('[machine]\nkinematics = "geared"\n[design]\ngear_ratio = 4.0\n'
                 '[joints]\nvelocity_mm_s = 1000\nacceleration_mm_s2 = 10000\n')
    m = Machine.from_toml(f)
    assert isinstance(m.kinematics, GearedCartesian) and m.kinematics.ratio == 4.0
    assert m.name == "Geared (machine file)"
    # the key is documented and owned by the new kinematics
    keys, owner = machine_keys()
    assert owner["design.gear_ratio"] == "geared" and "`design.gear_ratio`" in keys_markdown()
    prog = tmp_path / "p.nc"
    prog.write_text("G21 G90 G61\nG0 X0 Y0 Z0\nG0 X90\nG1 Y20 F600\nM2\n")
    res = run_job(prog, JobOptions(machine=m, out_dir=str(tmp_path), simulate=False, jerk_limit=False))
    assert res.ok and res.plan is not None
    # joints at 4 mm per tool mm: the rapid is limited to 250 mm/s and 2500 mm/s^2 of tool motion
    v, a = 1000.0 / 4, 10000.0 / 4
    rapid = 90 / v + v / a
    feed = 20 / 10.0 + 10.0 / a          # 600 mm/min = 10 mm/s, reached in 0.02 mm
    assert res.plan.cycle_time_s == pytest.approx(rapid + feed, rel=1e-5)
    from orthoglide_cam.output import setpoints
    t, rho, line = setpoints.read(res.outputs["setpoints"])
    P = m.to_machine(np.array([[90.0, 20.0, 0.0]]))
    assert np.allclose(rho[-1], 4.0 * P[0], atol=1e-6)
    assert res.plan.peak_joint_velocity_ratio == pytest.approx(1.0, abs=1e-6)


def test_keys_of_a_kinematics_are_refused_elsewhere(tmp_path, geared):
    f = tmp_path / "m.toml"
    f.write_text('[design]\ngear_ratio = 4.0\n')
    with pytest.raises(MachineFileError, match="design.gear_ratio applies to the geared kinematics, not to orthoglide"):
        Machine.from_toml(f)


def test_unregistered_kinematics_is_refused(tmp_path):
    f = tmp_path / "m.toml"
    f.write_text('[machine]\nkinematics = "geared"\n')
    with pytest.raises(MachineFileError, match=r"machine.kinematics must be one of orthoglide, cartesian, orthoglide-table, got 'geared'"):
        Machine.from_toml(f)
    assert math.isfinite(Machine.default().kinematics.speed_bound_factor)
