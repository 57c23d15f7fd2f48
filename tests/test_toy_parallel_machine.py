"""A new parallel machine is one module and one registry entry: a linear delta (three vertical
towers, each carriage holding the platform through a rod of length L), defined in this file alone,
is chosen by a machine file and runs a program through the whole job: the reach check, TOPP-RA
and the jerk-limited stream through its own J^-1, the stock removal, the setpoints and the JSON
and HTML reports. No stage is told which machine it runs on."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import pytest

from orthoglide_cam import Machine
from orthoglide_cam import kinematics as K
from orthoglide_cam.job import JobOptions, run_job
from orthoglide_cam.schema import NUMBER, Key

TOWER_DEG = (90.0, 210.0, 330.0)


@dataclass(frozen=True)
class LinearDelta(K.Kinematics):
    """rho_i = z + sqrt(L^2 - |q_i|^2), q_i = (x, y) - tower_i: the carriage height of tower i
    when the platform's tool point is at P (machine frame, mm). J^-1 row i = (-q_i / s_i, 1)."""
    rod_length_mm: float
    tower_radius_mm: float
    joint_offset_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))

    name: ClassVar[str] = "linear-delta"
    joint_names: ClassVar[tuple] = ("tower_a", "tower_b", "tower_c")
    joint_units: ClassVar[tuple] = ("mm", "mm", "mm")
    keys: ClassVar[tuple] = (Key("design.rod_length_mm", NUMBER, "delta rod length L", default=250.0),
                             Key("design.tower_radius_mm", NUMBER, "towers' distance from the axis", default=150.0))

    @classmethod
    def from_config(cls, values, given, preset):
        return cls(float(values["design.rod_length_mm"]), float(values["design.tower_radius_mm"]))

    # ------------------------------------------------------------------ geometry
    @property
    def towers(self) -> np.ndarray:
        a = np.radians(TOWER_DEG)
        return self.tower_radius_mm * np.stack([np.cos(a), np.sin(a)], axis=1)     # (3, 2)

    @property
    def cube_min(self):
        h = 0.2 * self.rod_length_mm
        return np.array([-h, -h, 0.0])

    @property
    def cube_max(self):
        h = 0.2 * self.rod_length_mm
        return np.array([h, h, 2 * h])

    def _q(self, P):
        P = K.points(P)
        return P[:, None, :2] - self.towers[None], P

    def _xy_extremes(self, lo, hi):
        """Per tower: the least and the greatest |q| over the box's xy rectangle."""
        near = np.clip(self.towers, lo[:2], hi[:2]) - self.towers
        corners = np.array([[x, y] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
        far = np.linalg.norm(corners[None] - self.towers[:, None], axis=2).max(axis=1)
        return np.linalg.norm(near, axis=1), far

    @property
    def joint_min_mm(self):
        return self.joint_range(self.cube_min, self.cube_max)[0]

    @property
    def joint_max_mm(self):
        return self.joint_range(self.cube_min, self.cube_max)[1]

    def joint_range(self, box_min, box_max):
        lo, hi = np.asarray(box_min, float), np.asarray(box_max, float)
        near, far = self._xy_extremes(lo, hi)
        L2 = self.rod_length_mm ** 2
        return (lo[2] + np.sqrt(L2 - far ** 2) + self.joint_offset_mm,
                hi[2] + np.sqrt(L2 - near ** 2) + self.joint_offset_mm)

    @property
    def speed_bound_factor(self):
        # |rho_i'| <= |row_i| |P'|, |row_i|^2 = 1 + |q|^2 / s^2, largest at the farthest corner
        _, far = self._xy_extremes(self.cube_min, self.cube_max)
        s2 = self.rod_length_mm ** 2 - far ** 2
        return float(1.0 / np.sqrt(1.0 + far ** 2 / s2).max())

    def design_rows(self):
        return [("rod length L", f"{self.rod_length_mm:.3f} mm"), ("tower radius", f"{self.tower_radius_mm:.3f} mm")]

    def report_fields(self, jerk_limited=True):
        return {"rod_length_mm": self.rod_length_mm}

    # ------------------------------------------------------------------ the interface
    def in_domain(self, P):
        q, _ = self._q(P)
        return np.all(np.einsum("nij,nij->ni", q, q) < self.rod_length_mm ** 2, axis=1)

    def _s(self, q):
        return np.sqrt(np.maximum(self.rod_length_mm ** 2 - np.einsum("nij,nij->ni", q, q), 0.0))

    def joints_of(self, P):
        q, P = self._q(P)
        return P[:, 2:3] + self._s(q) + self.joint_offset_mm

    def assembles(self, R):
        return np.all(np.isfinite(self.points_of(R)), axis=1)

    def points_of(self, R):
        """Trilateration: the platform point L from the three carriages, below them."""
        h = np.atleast_2d(np.asarray(R, float)) - self.joint_offset_mm
        C = np.concatenate([np.broadcast_to(self.towers, (len(h), 3, 2)), h[:, :, None]], axis=2)
        e1 = C[:, 1] - C[:, 0]
        d = np.linalg.norm(e1, axis=1)
        e1 /= d[:, None]
        t = C[:, 2] - C[:, 0]
        i = np.einsum("ni,ni->n", e1, t)
        e2 = t - i[:, None] * e1
        j = np.linalg.norm(e2, axis=1)
        e2 /= j[:, None]
        e3 = np.cross(e1, e2)
        e3 *= np.where(e3[:, 2] > 0, -1.0, 1.0)[:, None]      # the solution below the carriages
        x = d / 2
        y = (i * i + j * j) / (2 * j) - i * x / j
        z2 = self.rod_length_mm ** 2 - x * x - y * y
        z = np.where(z2 >= 0, np.sqrt(np.abs(z2)), np.nan)
        return C[:, 0] + x[:, None] * e1 + y[:, None] * e2 + z[:, None] * e3

    def inverse_jacobian(self, P):
        q, _ = self._q(P)
        s = self._s(q)
        Ji = np.ones((len(q), 3, 3))
        Ji[:, :, :2] = -q / s[:, :, None]
        return Ji

    def joint_path(self, P, dP, ddP):
        q, P = self._q(P)
        dP, ddP = K.points(dP), K.points(ddP)
        s = self._s(q)
        qd = np.einsum("nij,nj->ni", q, dP[:, :2])          # q . q'
        s1 = -qd / s
        s2 = -(np.einsum("ni,ni->n", dP[:, :2], dP[:, :2])[:, None] + np.einsum("nij,nj->ni", q, ddP[:, :2])) / s \
            - qd ** 2 / s ** 3
        return (P[:, 2:3] + s + self.joint_offset_mm, dP[:, 2:3] + s1, ddP[:, 2:3] + s2)

    def velocity_factors(self, P):
        # tool speed per unit joint speed along the principal directions: 1 / singular values of J^-1
        sv = np.linalg.svd(self.inverse_jacobian(P), compute_uv=False)
        return np.sort(1.0 / sv, axis=1)[:, ::-1]


@pytest.fixture
def delta_machine(tmp_path):
    K.register(LinearDelta)
    f = tmp_path / "delta.toml"
    f.write_text('[machine]\nkinematics = "linear-delta"\nname = "toy delta"\n'
                 '[design]\nrod_length_mm = 250\ntower_radius_mm = 150\n'
                 '[joints]\nvelocity_mm_s = 300\nacceleration_mm_s2 = 3000\n')
    yield Machine.from_toml(f)
    del K.REGISTRY["linear-delta"]


def test_the_delta_formulas_agree_with_each_other(delta_machine):
    k = delta_machine.kinematics
    rng = np.random.default_rng(3)
    P = rng.uniform(k.cube_min, k.cube_max, (200, 3))
    assert np.allclose(k.points_of(k.joints_of(P)), P, atol=1e-9)
    # J^-1 and the joint path's derivatives against finite differences
    dP, ddP = rng.normal(size=(200, 3)), rng.normal(size=(200, 3))
    h = 1e-4
    rho, r1, r2 = k.joint_path(P, dP, ddP)
    f = lambda t: k.joints_of(P + t * dP + 0.5 * t * t * ddP)  # noqa: E731
    assert np.allclose(r1, (f(h) - f(-h)) / (2 * h), atol=1e-6)
    assert np.allclose(r2, (f(h) - 2 * f(0) + f(-h)) / h ** 2, atol=1e-4)
    assert np.allclose(np.einsum("nij,nj->ni", k.inverse_jacobian(P), dP), r1, atol=1e-12)
    # the speed bound is sound: a tool speed of it keeps every joint within the speed
    speed = np.abs(np.einsum("nij,nj->ni", k.inverse_jacobian(P), dP / np.linalg.norm(dP, axis=1)[:, None]))
    assert np.all(speed * k.speed_bound_factor <= 1 + 1e-12)
    lo, hi = k.joint_range(k.cube_min, k.cube_max)
    assert np.all(k.joints_of(P) >= lo - 1e-9) and np.all(k.joints_of(P) <= hi + 1e-9)


def test_a_program_runs_end_to_end_on_the_delta(tmp_path, delta_machine):
    prog = tmp_path / "slot.nc"
    prog.write_text("G21 G90 G17\nT1 M6\nS10000 M3\nG0 X-20 Y-10 Z15\nG1 Z-2 F300\nG1 X20 F900\n"
                    "G2 X20 Y10 I0 J10\nG1 X-20\nG0 Z15\nM5\nM2\n")
    res = run_job(prog, JobOptions(machine=delta_machine, out_dir=str(tmp_path), tools=("1:flat:6",),
                                   stock="-30,-20,-10,30,20,0", json_path=str(tmp_path / "r.json"),
                                   html_path=str(tmp_path / "r.html")))
    assert res.ok, res.findings
    codes = {f.code for f in res.findings}
    assert "STREAM_WITHIN_LIMITS" in codes and res.plan.jerk_limited
    # the slot cut through the delta's simulation: 40 mm x 6 mm x 2 mm plus the half ring
    assert res.sim is not None and res.sim.removed_volume_mm3 > 40 * 6 * 2
    # the stream the drives get is the delta's joints: back through its FK to the program's path
    from orthoglide_cam.output import setpoints
    t, rho, line = setpoints.read(res.outputs["setpoints"])
    P = delta_machine.kinematics.points_of(rho)
    assert np.all(delta_machine.kinematics.in_domain(P))
    end = delta_machine.to_machine(np.array([[-20.0, 10.0, 15.0]]))[0]
    assert np.allclose(P[-1], end, atol=1e-6)
    # the stream, as its own differences show it: within every joint limit of the delta, the jerk
    # limit (assumed, 50 x the acceleration per second) binding on some joint
    assert res.plan.peak_joint_velocity_ratio <= 1.005 and res.plan.peak_joint_acceleration_ratio <= 1.01
    assert 0.9 < res.plan.peak_joint_jerk_ratio <= 1.01 and res.plan.peak_feed_ratio <= 1 + 1e-6
    # the reports, written by the job, name the delta's own design figures
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep == json.loads(json.dumps(res.report)) and rep["machine"]["rod_length_mm"] == 250.0
    html = (tmp_path / "r.html").read_text()
    assert "rod length L" in html and "toy delta" in html
    assert "OK" in res.summary.splitlines()[0]
