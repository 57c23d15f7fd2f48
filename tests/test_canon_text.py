"""rs274 canonical text: reading LinuxCNC's output and printing ours in the same shape."""
from pathlib import Path

import numpy as np
import pytest

from orthoglide_cam import canon
from orthoglide_cam.canon_text import format_canon, read_canon
from orthoglide_cam.tooltable import parse_tbl, read_tbl

CORPUS = Path(__file__).resolve().parents[1] / ".." / "shared" / "corpus"
PROGRAMS = CORPUS / "programs"

SAMPLE = """\
    1 N..... USE_LENGTH_UNITS(CANON_UNITS_INCHES)
    2 N..... SELECT_PLANE(CANON_PLANE_XZ)
    3 N..... STRAIGHT_TRAVERSE(1.0000, 2.0000, 3.0000, 0.0000, 0.0000, 0.0000)
    4 N..... SET_FEED_RATE(10.0000)
    5 N..... ARC_FEED(3.0000, 2.0000, 3.0000, 1.5000, -2, 4.0000, 0.0000, 0.0000, 0.0000)
    6 N..... SET_FEED_MODE(0, 1)
    7 N..... SET_FEED_RATE(30.0000)
    8 N..... STRAIGHT_FEED(0.0000, 0.0000, 0.0000, 0.0000, 0.0000, 0.0000)
    9 N..... DWELL(1.5000)
   10 N..... PROGRAM_END()
"""


def test_read_units_planes_arcs_and_inverse_time():
    p = read_canon(SAMPLE)
    m = p.motions
    assert list(m["kind"]) == [canon.RAPID, canon.ARC, canon.FEED, canon.DWELL, canon.END]
    assert np.allclose(m[0]["end"], [25.4, 50.8, 76.2])
    arc = m[1]
    # G18: first axis z, second x, axis y
    assert arc["plane"] == 18 and arc["turns"] == -2
    assert np.allclose(arc["end"], [2 * 25.4, 4 * 25.4, 3 * 25.4])
    assert np.allclose(arc["center"], [1.5 * 25.4, 50.8, 3 * 25.4])
    assert np.isclose(arc["feed_mm_s"], 10 * 25.4 / 60)
    assert np.isclose(m[2]["duration_s"], 2.0) and np.isnan(m[2]["feed_mm_s"])
    assert np.isclose(m[3]["duration_s"], 1.5)


def test_format_round_trips():
    p = read_canon(SAMPLE)
    q = read_canon("\n".join(format_canon(p)))
    mv = lambda x: x.motions[np.isin(x.motions["kind"], canon.MOTION_KINDS)]  # noqa: E731
    for f in ("end", "center"):
        assert np.allclose(mv(p)[f], mv(q)[f], atol=1e-6)
    assert list(mv(p)["turns"]) == list(mv(q)["turns"])
    assert np.allclose(mv(p)["feed_mm_s"], mv(q)["feed_mm_s"], equal_nan=True)


@pytest.mark.skipif(not PROGRAMS.exists(), reason="shared corpus absent")
@pytest.mark.parametrize("name", ["tort.ngc", "bear.nc", "hole-circle.ngc"])
def test_corpus_canon_round_trip(name):
    p = read_canon(PROGRAMS / f"{name}.canon")
    q = read_canon("\n".join(format_canon(p)))
    mv = lambda x: x.motions[np.isin(x.motions["kind"], canon.MOTION_KINDS)]  # noqa: E731
    assert len(mv(p)) == len(mv(q)) > 0
    assert np.abs(mv(p)["end"] - mv(q)["end"]).max() < 1e-6
    assert np.abs(mv(p)["center"] - mv(q)["center"]).max() < 1e-6


def test_tool_table(tmp_path):
    tools = parse_tbl("T1 P1 D3.175 Z0 ;generic tool 1\nT7 P3 Z-12.5 D6\n\n; comment only\n")
    assert tools[1].diameter_mm == 3.175 and tools[1].comment == "generic tool 1"
    assert tools[7].z_offset_mm == -12.5 and tools[7].pocket == 3
    f = tmp_path / "t.tbl"
    f.write_text("T2 P2 D0.25 Z1\n")
    assert read_tbl(f, mm_per_unit=25.4)[2].diameter_mm == pytest.approx(6.35)
    from orthoglide_cam import OrthoglideError
    with pytest.raises(OrthoglideError, match=":2: error"):
        f.write_text("T1 P1 D3\nT2 garbage\n")
        read_tbl(f)
