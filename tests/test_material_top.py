"""The material-top screen (``orthoglide_cam.sim.material_top``) and the retracts from the cut just made
(``timeline.retracts_inside_previous``): a sweep they clear meets no material, by the exact measure
(the stock minus every earlier cut, in manifold3d), on random programs and every tool shape; and
the part made with the cleared sweeps left out of the union is the part of the plain union of
every sweep."""
from __future__ import annotations

import numpy as np
import pytest

from orthoglide_cam import canon
from orthoglide_cam.sim import removal, simulation, solids, stock, timeline, workers
from orthoglide_cam.machine import Machine, Tool
from orthoglide_cam.sim.material_top import MaterialTop, lower_surface_mm

BOX = [0.0, 0.0, -8.0, 40.0, 30.0, 0.0]
TOOLS = [Tool(1, "ball", 4.0, flute_length_mm=12.0), Tool(1, "flat", 3.0, flute_length_mm=6.0),
         Tool(1, "bull", 5.0, corner_radius_mm=1.0, flute_length_mm=10.0),
         Tool(1, "vee", 4.0, tip_angle_deg=60.0, flute_length_mm=8.0)]


def random_program(rng, n_rows=8, n_rapids=12):
    """A pocket of rows of feeds at random depths (deeper than some flutes reach), with retracts
    (some not out of the material) between them, then rapids at random over the pocket, at
    random heights: rapids that meet material and rapids that do not."""
    pts, kinds = [[2.0, 2.0, 3.0]], []

    def go(p, kind):
        pts.append(list(p))
        kinds.append(kind)
    for i in range(n_rows):
        y = 6.0 + i * rng.uniform(0.8, 1.6)
        depth = rng.uniform(-4.0, -1.0)
        go([6.0, y, 3.0], canon.RAPID)
        go([6.0, y, depth], canon.FEED)
        for x in np.linspace(10.0, 34.0, rng.integers(2, 6)):
            go([x, y + rng.uniform(-0.3, 0.3), depth + rng.uniform(-0.5, 0.5)], canon.FEED)
        go([pts[-1][0], pts[-1][1], rng.choice([3.0, rng.uniform(-1.0, 0.0)])], canon.RAPID)
    for _ in range(n_rapids):
        a = [rng.uniform(8.0, 32.0), rng.uniform(8.0, 14.0), rng.uniform(-5.0, 0.5)]
        b = [rng.uniform(8.0, 32.0), rng.uniform(8.0, 14.0), a[2] + rng.uniform(-0.5, 0.5)]
        go([pts[-1][0], pts[-1][1], 3.0], canon.RAPID)
        go([a[0], a[1], 3.0], canon.RAPID)
        go(a, canon.RAPID)
        go(b, canon.RAPID)
    p = np.asarray(pts, float)
    m = canon.empty(len(kinds))
    m["kind"], m["start"], m["end"] = kinds, p[:-1], p[1:]
    m["spindle_rpm"], m["tool"], m["line"] = 10000.0, 1, np.arange(len(m)) + 1
    m["feed_mm_s"] = np.where(m["kind"] == canon.RAPID, np.nan, 10.0)
    return m


def _timeline(m, tool, tol):
    """The simulation's own groups and timeline for ``m`` (captured from the moment checks)."""
    seen = {}
    checks = removal.moment_checks

    def capture(seg, gid, keep, solids, timeline, *a, **k):
        seen["timeline"] = timeline
        return checks(seg, gid, keep, solids, timeline, *a, **k)
    removal.moment_checks = capture
    try:
        r = simulation.simulate(m, {1: tool}, stock.Stock.from_box(BOX), Machine.default(), workers=1,
                           tool_tolerance_mm=tol)
    finally:
        removal.moment_checks = checks
    return r, seen["timeline"]


@pytest.mark.parametrize("tool", TOOLS, ids=[t.shape for t in TOOLS])
@pytest.mark.parametrize("seed", [1, 2])
def test_a_cleared_sweep_meets_no_material_and_the_part_is_the_plain_unions(tool, seed):
    import manifold3d as mf
    rng = np.random.default_rng(seed)
    m = random_program(rng)
    tol = 0.05
    r, tl = _timeline(m, tool, tol)
    G = len(tl.offsets) - 1
    hulls = [tl.hull(g) for g in range(G)]
    cleared = tl.top.clear_many(tl.lo, tl.hi, np.arange(G))
    # and the retracts straight up from the cut just made (timeline.retracts_inside_previous)
    assert np.any(tl.inside_previous & ~cleared)
    cleared |= tl.inside_previous
    # the shank's sweep of each rapid too (the moment checks screen it the same way)
    sol = tl.solids[1]
    assert cleared.sum() < G
    if tool.shape != "vee":        # a vee leaves ridges between rows: the rapids over them stay unproven
        assert cleared.sum() > 0
    material = stock.Stock.from_box(BOX).solid
    for g in range(G):
        if cleared[g]:
            # (coincident faces of the retract and the cut it leaves round to ~1e-7 mm^3 in manifold3d;
            # the contact threshold is 1e-4 mm^3 or more)
            assert (hulls[g] ^ material).volume() <= 1e-6, f"sweep {g} cleared but meets material"
        if sol.shank_points is not None:
            path = tl.paths[tl.offsets[g]:tl.offsets[g + 1]]
            lo = path.min(0) + sol.shank_points.min(0)
            hi = path.max(0) + sol.shank_points.max(0)
            if tl.top.clear(lo, hi, g):
                assert (solids.hull_of(sol.shank_points, path) ^ material).volume() <= 1e-6
        material = material - hulls[g]
    plain = stock.Stock.from_box(BOX).solid - mf.Manifold.batch_boolean(hulls, mf.OpType.Add)
    assert r.part_volume_mm3 == pytest.approx(plain.volume(), rel=1e-7)
    # the screen claims no more than the tool's true lower surface allows: after the program, the
    # bound over each cell is at or above the part's top over it (rays down through the part)
    idx = rng.choice(tl.top.nx * tl.top.ny, 150, replace=False)
    cx, cy = (tl.top.box[0] + (idx // tl.top.ny + 0.5) * tl.top.cell,
              tl.top.box[1] + (idx % tl.top.ny + 0.5) * tl.top.cell)
    top_after = tl.top.top_before(idx, G)
    part = r.part
    for x, y, h in zip(cx, cy, top_after):
        column = part ^ workers.box_manifold([x - 1e-3, y - 1e-3, BOX[2] - 1], [x + 1e-3, y + 1e-3, BOX[5] + 1])
        if not column.is_empty():
            assert column.bounding_box()[5] <= h + 1e-9


def test_lower_surface_of_each_shape():
    ball, flat = Tool(1, "ball", 4.0, flute_length_mm=12.0), Tool(1, "flat", 4.0, flute_length_mm=12.0)
    bull = Tool(1, "bull", 4.0, corner_radius_mm=1.0, flute_length_mm=12.0)
    vee = Tool(1, "vee", 4.0, tip_angle_deg=90.0, flute_length_mm=12.0)
    d = np.array([0.0, 1.0, 2.0, 2.5])
    assert np.allclose(lower_surface_mm(ball, d)[:3], [0.0, 2.0 - np.sqrt(3.0), 2.0])
    assert np.allclose(lower_surface_mm(flat, d)[:3], 0.0)
    assert np.allclose(lower_surface_mm(bull, d)[:3], [0.0, 0.0, 1.0])
    assert np.allclose(lower_surface_mm(vee, d)[:3], [0.0, 1.0, 2.0])
    for t in (ball, flat, bull, vee):
        assert np.isinf(lower_surface_mm(t, d)[3])       # beyond the radius: no cover claimed
    # flutes shorter than the curve: no cover claimed above them
    short = Tool(1, "ball", 4.0, flute_length_mm=1.0)
    assert np.isinf(lower_surface_mm(short, np.array([1.9]))[0])


def test_sections_grow_upwards_for_the_tools_and_not_for_a_waisted_one():
    for tool in TOOLS:
        assert timeline.within_top_section(solids.tool_solid(tool, 0.05).cutter_points)
    # a ball cut below its equator by short flutes: its top ring is no longer the widest section
    short = Tool(1, "ball", 6.35, flute_length_mm=2.0)
    assert not timeline.within_top_section(solids.tool_solid(short, 0.03).cutter_points)
    waist = np.array([[2, 0, 0], [0, 2, 0], [-2, 0, 0], [0, -2, 0], [1, 0, 1], [0, 1, 1], [-1, 0, 1], [0, -1, 1]], float)
    assert not timeline.within_top_section(waist)


def test_no_cut_leaves_the_stock_top():
    top = MaterialTop(np.zeros((0, 3)), np.zeros(1, np.int64), [], BOX)
    assert not top.clear([1, 1, -1], [2, 2, 1], 0)
    assert top.clear([1, 1, 0], [2, 2, 1], 0)           # on the top face: touches, meets nothing
    assert top.clear([50, 50, -5], [60, 60, 1], 0)      # beside the stock


@pytest.mark.parametrize("batch", [MaterialTop.BATCH_CANDIDATES, 500])
def test_the_compiled_build_gives_the_numpy_records(monkeypatch, batch):
    """``material_top_kernel.lower_batch`` against the numpy build it replaces on long programs:
    the same lowerings (cell, cut, new top) to the bit, for every tool shape (one program cut
    with all four tools in turn, and an unknown shape that removes nothing), in one batch and in
    batches of 500 candidate cells (the flute condition reads the bound before each batch)."""
    monkeypatch.setattr(MaterialTop, "BATCH_CANDIDATES", batch)
    rng = np.random.default_rng(3)
    paths, offsets, tools = [], [0], []
    odd = Tool(1, "flat", 3.0, flute_length_mm=6.0)
    object.__setattr__(odd, "shape", "taper")          # no lower surface known: no lowering
    for k in range(10):
        m = random_program(rng, n_rows=4, n_rapids=3)
        for mo in m:
            paths += [mo["start"], mo["end"]]
            offsets.append(len(paths))
            tools.append((TOOLS + [odd])[k % 5])
    paths, offsets = np.asarray(paths, float), np.asarray(offsets, np.int64)
    here = MaterialTop(paths, offsets, tools, BOX, compiled=False)
    kernel = MaterialTop(paths, offsets, tools, BOX, compiled=True)
    assert len(here._key) > 1000
    np.testing.assert_array_equal(kernel._key, here._key)
    np.testing.assert_array_equal(kernel._top, here._top)
