"""Hand-built canonical motion arrays for the tool path, planner and setpoint tests."""
import numpy as np

from orthoglide_cam import canon


def moves(points, kind=canon.FEED, feed=50.0, line_step=10, **fields):
    """Consecutive straight moves through program-frame points, lines numbered by ``line_step``."""
    pts = np.asarray(points, float)
    a = canon.empty(len(pts) - 1)
    a["kind"] = kind
    a["line"] = np.arange(1, len(a) + 1) * line_step
    a["start"], a["end"] = pts[:-1], pts[1:]
    a["feed_mm_s"] = np.nan if kind == canon.RAPID else feed
    for k, v in fields.items():
        a[k] = v
    return a


def arc(start, end, center, plane=17, turns=1, feed=20.0, line=1):
    """One arc (or helix, when start and end differ along the plane normal)."""
    a = canon.empty(1)
    a["kind"], a["line"] = canon.ARC, line
    a["start"], a["end"], a["center"] = start, end, center
    a["plane"], a["turns"], a["feed_mm_s"] = plane, turns, feed
    return a


def assert_same_records(a, b):
    """Two motion arrays field by field: floats to 1e-9 mm (NaN equal to NaN), the rest exactly."""
    assert len(a) == len(b)
    for name in a.dtype.names:
        if a[name].dtype.kind == "f":
            np.testing.assert_allclose(a[name], b[name], atol=1e-9, rtol=0, err_msg=name)
        else:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
