"""Canon records of table-machine programs built directly (start_abc / end_abc filled), for the
part-frame stock tests until the interpreter fills them from A/B/C words."""
import numpy as np

from orthoglide_cam import Machine, canon

AXES = {"a": {"a_range_deg": [-30.0, 110.0], "a_velocity_deg_s": 90.0, "a_acceleration_deg_s2": 900.0},
        "b": {"b_range_deg": [-120.0, 30.0], "b_velocity_deg_s": 90.0, "b_acceleration_deg_s2": 900.0},
        "c": {"c_range_deg": [-360.0, 360.0], "c_velocity_deg_s": 180.0, "c_acceleration_deg_s2": 1800.0}}
CUBE_CENTRE = -26.795


def table_machine(layout="A", rot=(CUBE_CENTRE, CUBE_CENTRE, CUBE_CENTRE), stock=None, fixture=None,
                  **table) -> Machine:
    t = {"layout": layout, "x_rot_point_mm": rot[0], "y_rot_point_mm": rot[1], "z_rot_point_mm": rot[2],
         "part_offset_mm": [0.0, 0.0, 0.0]}
    for ax in {"A": "a", "AC": "ac", "BC": "bc"}[layout]:
        t.update(AXES[ax])
        if ax == "a":
            t["a_range_deg"] = [-100000.0, 100000.0]     # a rotary axis that turns without end
    t.update(table)
    data = {"machine": {"kinematics": "orthoglide-table"}, "table": t}
    if stock is not None or fixture is not None:
        data["stock"] = {k: list(v) for k, v in (("box_mm", stock), ("fixture_box_mm", fixture)) if v is not None}
    return Machine.from_dict(data)


class Moves:
    """Appends canon records: ``line(kind, xyz, abc)`` from the current pose, ``arc(...)``."""

    def __init__(self, start=(0.0, 0.0, 50.0), abc=(0.0, 0.0, 0.0), tool=1, rpm=10000.0, feed_mm_s=10.0):
        self.rows = []
        self.pos = np.asarray(start, float)
        self.abc = np.asarray(abc, float)
        self.tool, self.rpm, self.feed = tool, rpm, feed_mm_s

    def _row(self, kind, end, abc):
        r = canon.empty(1)[0]
        r["kind"], r["line"], r["tool"], r["spindle_rpm"] = kind, len(self.rows) + 1, self.tool, self.rpm
        r["start"], r["end"] = self.pos, end
        r["start_abc"], r["end_abc"] = self.abc, abc
        if kind != canon.RAPID:
            r["feed_mm_s"] = self.feed
        self.rows.append(r)
        self.pos, self.abc = np.asarray(end, float), np.asarray(abc, float)
        return r

    def line(self, kind, end=None, abc=None):
        end = self.pos if end is None else np.asarray(end, float)
        abc = self.abc if abc is None else np.asarray(abc, float)
        return self._row(kind, end, abc)

    def arc(self, end, centre, plane, turns, abc):
        r = self._row(canon.ARC, np.asarray(end, float), np.asarray(abc, float))
        r["center"], r["plane"], r["turns"] = centre, plane, turns
        return r

    def spindle(self, rpm):
        self.rpm = rpm

    def array(self) -> np.ndarray:
        a = canon.empty(len(self.rows))
        for i, r in enumerate(self.rows):
            a[i] = r
        return a


def turning(stock_radius=20.0, cut_radius=18.0, x_start=-10.0, x_end=10.0, feed_per_turn=4.0,
            clear=25.0, rpm=10000.0):
    """A rotary turning job on a layout "A" machine: the A axis along X through program zero; the
    tool (axis radial, machine +Z) comes down at x_start, turns the part one full turn there, feeds
    along X turning (a helix about X of cut_radius: G19 arcs whose A moves 360 deg per turn, so the
    machine-frame tool point stays on top of the axis), one full turn at x_end, and retracts.
    In the part frame the tool point w = R_x(-A) (0, 0, r) = (x, r sin A, r cos A): clockwise about +X."""
    m = Moves(start=(x_start, 0.0, clear), rpm=rpm)
    m.line(canon.RAPID, (x_start, 0.0, clear))
    m.line(canon.FEED, (x_start, 0.0, cut_radius))
    turns = round((x_end - x_start) / feed_per_turn)
    a = 0.0
    for x0, x1, n in ((x_start, x_start, 1), (x_start, x_end, turns), (x_end, x_end, 1)):
        if n == 0:
            continue
        m.arc((x1, 0.0, cut_radius), (x0, 0.0, 0.0), 19, -n, (a + 360.0 * n, 0.0, 0.0))
        a += 360.0 * n
    m.line(canon.FEED, (x_end, 0.0, clear))
    return m.array()
