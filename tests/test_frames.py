"""The frame maps written once (``frames``): program <-> absolute as LinuxCNC's canon layer
applies the offsets, tool tip <-> machine frame, and the per-motion gauge lengths."""
import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orthoglide_cam.path import frames
from orthoglide_cam.machine import Machine, Tool

import canon_reader

coord = st.floats(-500, 500)
vec = st.tuples(coord, coord, coord)


@settings(max_examples=100, deadline=None)
@given(p=vec, g5x=vec, g92=vec, tlo=vec, deg=st.one_of(st.just(0.0), st.floats(-180, 180)))
def test_program_absolute_round_trip_and_work_offset(p, g5x, g92, tlo, deg):
    rot = frames.xy_rotation(deg)
    a = frames.to_absolute(*p, g5x, rot, tlo, g92)
    assert frames.to_program(*a, g5x, rot, tlo, g92) == pytest.approx(p, abs=1e-9)
    # the records' work offset (G5x + rotated G92) gives the same absolute point without g92
    w = frames.work_offset(g5x, rot, g92)
    assert frames.to_absolute(*p, w, rot, tlo) == pytest.approx(a, abs=1e-9)
    # by hand: R (p + g92) + g5x + tlo
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    x, y = p[0] + g92[0], p[1] + g92[1]
    assert a == pytest.approx((c * x - s * y + g5x[0] + tlo[0], s * x + c * y + g5x[1] + tlo[1],
                               p[2] + g92[2] + g5x[2] + tlo[2]), abs=1e-9)


def test_records_to_program_inverts_what_the_canon_reader_applies():
    text = ("SET_G5X_OFFSET(1, 10.0, 20.0, 5.0, 0, 0, 0)\nSET_G92_OFFSET(-2.0, 1.0, 0.5, 0, 0, 0)\n"
            "SET_XY_ROTATION(30.0)\nUSE_TOOL_LENGTH_OFFSET(0 0 -3, 0 0 0, 0 0 0)\n"
            "STRAIGHT_FEED(1.0, 2.0, 3.0, 0, 0, 0)\nARC_FEED(4.0, 2.0, 2.5, 2.0, 1, 3.0, 0, 0, 0)\n")
    prog = canon_reader.read_canon(text)
    mv = prog.moves
    back = frames.records_to_program(mv["end"], mv)
    assert back == pytest.approx(np.array([[1.0, 2, 3], [4.0, 2, 3]]), abs=1e-9)
    centre = frames.records_to_program(mv["center"][1:], mv[1:])
    assert centre[0, :2] == pytest.approx([2.5, 2.0], abs=1e-9)


def test_machine_frame_map_and_gauge_lengths():
    m = Machine.default()
    m = m.with_origin([1.0, -2.0, 3.0])
    m = dataclasses.replace(m, tools={1: Tool(number=1, gauge_length_mm=40.0)})
    tools = np.array([0, 1, 1, 0, 7])
    g = frames.gauge_lengths(tools, m.gauge_length)
    assert g.tolist() == [0.0, 40.0, 40.0, 0.0, 0.0]
    p = np.array([[0.0, 0, 0], [1, 2, 3], [4, 5, 6], [-1, -1, -1], [0, 0, 1]])
    P = m.to_machine(p, g)
    assert P == pytest.approx(m.program_origin + p @ m.rotation.T + g[:, None] * m.tool_axis)
    assert m.to_program(P, g) == pytest.approx(p)
    # the origin that puts a program point at a machine point
    o = frames.origin_placing([5.0, 6, 7], m.cube_centre, m.rotation)
    assert m.with_origin(o).to_machine(np.array([[5.0, 6, 7]]))[0] == pytest.approx(m.cube_centre)
