"""The machine page: contents, self-containment, the paper design, two designs side by side,
atomic output, and the page as headless Chromium draws it."""
import base64
import io
import re
import shutil
import subprocess

import numpy as np
import pytest

from orthoglide_cam import Machine
from orthoglide_cam.report import machine_page as MP

FAST = dict(resolution_mm=8.0, monte_carlo_points=100_000)
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def proto_page(tmp_path_factory):
    path = tmp_path_factory.mktemp("page") / "machine.html"
    MP.write_machine_report(Machine.default(), path, **FAST)
    return path


def _pngs(text):
    from PIL import Image
    return [Image.open(io.BytesIO(base64.b64decode(m))) for m in re.findall(r'src="data:image/png;base64,([^"]+)"', text)]


def test_page_is_self_contained_and_has_the_figures(proto_page):
    text = proto_page.read_text()
    assert not re.search(r'(src|href)="(?!data:)', text), "page refers to an outside file"
    imgs = _pngs(text)
    # 3D views, cross sections, diagonal, maps
    assert len(imgs) == 4 and all(im.size[0] > 400 and im.size[1] > 250 for im in imgs)
    for needle in ("Workspace in 3D", "Cross sections", "Velocity factor maps", "310.583 mm",
                   "(-126.795, -126.795, -126.795) .. (73.205, 73.205, 73.205)",
                   "126.795 .. 383.788 mm", "[0.5000, 2.0000]", "[0.5, 2]", "dm^3",
                   "yes (proved over the whole cube", "yes: 1 region"):
        assert needle in text, needle


def test_derived_volume_row_is_the_octree_figure():
    m = Machine.default()
    a = MP.analyse(m, **FAST)
    rows = dict(MP.derived_rows(a))
    v = float(rows["workspace volume (strokes, psi bounds)"].split()[0])
    assert v == pytest.approx(a.workspace.volume_mm3 / 1e6, abs=5e-4)
    mc = float(rows["  Monte-Carlo check"].split()[0])
    assert abs(mc - v) <= a.workspace.volume_error_mm3 / 1e6 + 4 * a.monte_carlo_mm3[1] / 1e6


def test_3d_figure_has_at_least_three_views():
    a = MP.analyse(Machine.default(), resolution_mm=8.0, monte_carlo_points=0)
    fig = MP.fig_workspace_3d(a)
    views = [ax for ax in fig.axes if ax.name == "3d"]
    assert len(views) >= 3
    assert len({(ax.elev, ax.azim) for ax in views}) == len(views)


def test_surface_quads_count_exposed_faces():
    g = np.zeros((3, 3, 3), bool)
    g[1, 1, 1] = True
    q, n = MP.surface_quads(g, np.zeros(3), 2.0)
    assert q.shape == (6, 4, 3) and np.allclose(np.abs(n).sum(axis=0), 2)
    g[2, 1, 1] = True
    q, n = MP.surface_quads(g, np.zeros(3), 2.0)
    assert len(q) == 10
    # every quad lies on the face its normal names, e.g. the +x face at x = 6 mm
    plus_x = q[n[:, 0] > 0]
    assert np.allclose(plus_x[:, :, 0], 6.0)
    # outward: moving along the normal from the face centre leaves the solid
    centre = q.mean(axis=1) + 0.5 * n
    idx = np.floor(centre / 2.0).astype(int)
    inside = (idx >= 0).all(1) & (idx < 3).all(1)
    assert not np.any(g[tuple(idx[inside].T)])


def test_paper_design_page_shows_its_own_cube_and_strokes(tmp_path):
    path = MP.write_design_report(tmp_path / "paper.html", 200.0, (1 / 3, 3.0), planes=["z=0"], **FAST)
    text = path.read_text()
    for needle in ("254.26", "(-123.336, -123.336, -123.336) .. (76.664, 76.664, 76.664)",
                   "61.668 .. 330.928 mm", "[0.4286, 3.0000]", "[0.3333, 3]"):
        assert needle in text, needle
    assert "-126.795" not in text and "383.788" not in text


def test_two_designs_side_by_side(tmp_path):
    path = MP.write_machine_report(Machine.default(), tmp_path / "both.html", compare_with=Machine.paper(),
                                   planes=["z=0"], **FAST)
    text = path.read_text()
    header = re.search(r"<tr><th>figure</th>(.*?)</tr>", text).group(1)
    assert header.count("<th>") == 2 and "prototype" in header and "paper" in header
    assert "display:flex" in text
    assert "383.788" in text and "330.928" in text
    assert len(_pngs(text)) == 2 * 3 + 2       # 3D, sections, diagonal side by side; maps per design


def test_failed_report_leaves_previous_page_intact(tmp_path, monkeypatch):
    path = tmp_path / "m.html"
    MP.write_machine_report(Machine.default(), path, resolution_mm=16.0, monte_carlo_points=0, planes=["z=0"])
    before = path.read_bytes()

    def broken(*a, **k):
        raise RuntimeError("disk on fire")
    monkeypatch.setattr(MP, "render_machine_report", broken)
    with pytest.raises(RuntimeError):
        MP.write_machine_report(Machine.default(), path, resolution_mm=16.0, monte_carlo_points=0, planes=["z=0"])
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.html"]


def test_custom_planes(tmp_path):
    a = MP.analyse(Machine.default(), resolution_mm=16.0, monte_carlo_points=0, planes=["x=0", "y=-50"])
    assert a.planes == ((0, 0.0), (1, -50.0))
    with pytest.raises(ValueError):
        MP.analyse(Machine.default(), resolution_mm=16.0, monte_carlo_points=0, planes=["q=1"])


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="no chromium")
def test_page_in_headless_chromium(proto_page, tmp_path):
    from PIL import Image
    shot = tmp_path / "page.png"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp_path / 'profile'}", "--hide-scrollbars", "--window-size=1400,3000",
           f"--screenshot={shot}", proto_page.resolve().as_uri()]
    subprocess.run(cmd, capture_output=True, timeout=120)
    assert shot.exists(), "chromium wrote no screenshot"
    im = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    assert im.shape[:2] == (3000, 1400)
    # the embedded figures were decoded and drawn: the 3D views and the sections' green are there
    ink = np.any(im < 200, axis=2).mean()
    assert ink > 0.05
    green = (np.abs(im - [0x8f, 0xc9, 0x8f]).sum(axis=2) < 30).mean()
    assert green > 0.01


def test_convergence_table_lists_levels_and_monte_carlo():
    a = MP.analyse(Machine.default(), **FAST)
    rows = MP.convergence_rows(a)
    assert [r[0] for r in rows[:-1]] == [lv.depth for lv in a.workspace.levels[-4:]]
    assert rows[-1][0] == "Monte Carlo"
    errors = [float(r[-1].split("+-")[1]) for r in rows[:-1]]
    assert errors == sorted(errors, reverse=True)


def test_table_flags_a_machine_whose_strokes_miss_its_cube():
    short = Machine.from_dict({"joints": {"stroke_max_mm": 375.0}})
    rows = dict(MP.derived_rows(MP.analyse(short, resolution_mm=16.0, monte_carlo_points=0)))
    assert rows["cube inside the workspace"] == "NO"
    assert "margin to the strokes -8.788 mm (the strokes do NOT cover the cube)" in rows["joint range the cube needs"]
    ok = dict(MP.derived_rows(MP.analyse(Machine.default(), resolution_mm=16.0, monte_carlo_points=0)))
    assert "margin to the strokes 0.000 mm" in ok["joint range the cube needs"]
    assert "NOT" not in ok["joint range the cube needs"]


def test_amplification_direction_reaches_the_table():
    a = MP.analyse(Machine.default(), resolution_mm=16.0, monte_carlo_points=0, direction=(0, 0, 2))
    assert a.direction == (0.0, 0.0, 1.0)
    row = dict(MP.derived_rows(a))["joint-rate amplification over the cube"]
    assert "(0.000, 0.000, 1.000)" in row
    with pytest.raises(ValueError):
        MP.analyse(Machine.default(), resolution_mm=16.0, monte_carlo_points=0, direction=(0, 0, 0))
