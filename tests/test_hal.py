"""The exported stream in LinuxCNC's own HAL: streamer plays it at the thread's period, ddt
differentiates it three times, sampler records it (skipped where LinuxCNC is not installed)."""
import shutil
from pathlib import Path

import numpy as np
import pytest

from orthoglide_cam.timing import jerk
from orthoglide_cam.output import setpoints
from orthoglide_cam.machine import Machine

from conftest import arc_corners, hal_play_and_sample, halrun

pytestmark = pytest.mark.skipif(shutil.which("halrun") is None, reason="LinuxCNC's halrun is not installed")

ROOT = Path(__file__).resolve().parents[1]
M = Machine.default()
RATE = 1000.0
PERIOD_NS = 1000000


@pytest.fixture(scope="module")
def stream(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("hal")
    p = jerk.plan(arc_corners(), M, rate_hz=RATE)
    path = tmp / "arc_corners.setpoints.hal"
    setpoints.write(p, path, fmt="hal", rate_hz=RATE, program_name="arc_corners")
    path.chmod(0o644)
    return p, path


def test_linuxcnc_ddt_of_the_stream_stays_within_the_limits(stream, tmp_path):
    p, path = stream
    rho_file = setpoints.read(path)[1]
    n = len(rho_file)
    nets = []
    # rho -> v -> a -> j through three ddt per joint; sampler pins 0-2 rho, 3-5 v, 6-8 a, 9-11 j
    for i in range(3):
        nets.append(f"net rho{i} streamer.0.pin.{i} => ddt.{i}.in sampler.0.pin.{i}")
        nets.append(f"net vel{i} ddt.{i}.out => ddt.{i + 3}.in sampler.0.pin.{i + 3}")
        nets.append(f"net acc{i} ddt.{i + 3}.out => ddt.{i + 6}.in sampler.0.pin.{i + 6}")
        nets.append(f"net jerk{i} ddt.{i + 6}.out => sampler.0.pin.{i + 9}")
    rec = hal_play_and_sample(path, n, tmp_path, stream_pins=3, sampled=12, nets=nets, ddt=9,
                              period_ns=PERIOD_NS)
    assert len(rec) == n
    # the positions LinuxCNC played are the file's (halsampler prints 6 decimals)
    assert np.allclose(rec[:, :3], rho_file, rtol=0, atol=5.01e-7)
    # ddt starts from 0: its first three outputs are the jump onto the stream, not the stream
    v, a, j = rec[3:, 3:6], rec[3:, 6:9], rec[3:, 9:12]
    assert np.max(np.abs(v) / M.joint_velocity_mm_s) <= 1.005
    assert np.max(np.abs(a) / M.joint_acceleration_mm_s2) <= 1.01
    assert np.max(np.abs(j) / M.jerk_limit_mm_s3) <= 1.01
    # and they are the stream's own differences (LinuxCNC differentiates what we checked)
    assert np.allclose(j[1:], np.diff(rho_file, 3, axis=0)[1:len(j)] * RATE ** 3, rtol=0,
                       atol=1e-3 * float(M.jerk_limit_mm_s3.min()))
    assert np.max(np.abs(a) / M.joint_acceleration_mm_s2) > 0.05     # it moved


def test_sample_stream_hal_plays_a_stream_and_checks_its_rate(stream, tmp_path):
    _, path = stream
    ok = halrun(ROOT / "samples" / "stream.hal", tmp_path, STREAM=path, PERIOD_NS=PERIOD_NS)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    wrong = halrun(ROOT / "samples" / "stream.hal", tmp_path, STREAM=path, PERIOD_NS=PERIOD_NS // 2)
    assert wrong.returncode != 0
    assert "is at 1000 Hz" in wrong.stdout + wrong.stderr
