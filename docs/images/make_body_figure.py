"""Draws docs/images/body-geometry.png: the Orthoglide's body as the body check models it
(kinematics/body.py, the ASSUMED default dimensions) at one pose, beside a side view of leg y over
a tall fixture. Run: python docs/images/make_body_figure.py"""
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from orthoglide_cam.checks import body
from orthoglide_cam.machine import Machine

OUT = Path(__file__).with_name("body-geometry.png")
FACES = [[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4], [1, 3, 7, 5]]
CORNERS = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)


def box(ax, centre, half, colour, alpha=0.35):
    c = centre + CORNERS * half
    ax.add_collection3d(Poly3DCollection([c[f] for f in FACES], facecolor=colour, edgecolor="k",
                                         linewidths=0.3, alpha=alpha))


def main():
    m = Machine.from_dict({"stock": {"fixture_box_mm": [-30, 66, -99, 30, 96, 80]}})
    k = m.kinematics
    P = np.array([[-26.8, -100.0, -35.0]])
    pose = k.body_pose(P, P)
    stock = body.program_box(m, [-40, -40, -20, 40, 40, 0], "stock")
    fixture = body.program_box(m, m.fixture_box_mm, "fixture")
    fig = Figure(figsize=(13, 6))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    colours = {"x": "#d62728", "y": "#2ca02c", "z": "#1f77b4"}
    for c, name in enumerate(pose.capsule_names):
        a, b = pose.capsule_a[0, c], pose.capsule_b[0, c]
        ax.plot(*np.stack([a, b]).T, color=colours[name[4]], lw=3)
    for j, name in enumerate(pose.box_names):
        col = colours.get(name[-1], "#7f7f7f") if name.startswith("carriage") else "#7f7f7f"
        box(ax, pose.box_centre[0, j], pose.box_half_mm[j], col)
    box(ax, stock.centre, stock.half, "#ff9f40", 0.5)
    box(ax, fixture.centre, fixture.half, "#8c564b", 0.5)
    ax.plot(*P.T, "k*", ms=10)
    ax.set_xlim(-150, 420); ax.set_ylim(-150, 420); ax.set_zlim(-130, 440)
    ax.set_box_aspect((1, 1, 1)); ax.view_init(22, -130)
    ax.set_xlabel("x mm"); ax.set_ylabel("y mm"); ax.set_zlabel("z mm")
    ax.set_title("legs x (red), y (green), z (blue): two bars each, carriages;\n"
                 "grey: platform and spindle housing; orange stock, brown fixture; * gauge line P",
                 fontsize=9)
    # side view: x = P_x plane, leg y over the fixture
    ax2 = fig.add_subplot(1, 2, 2)
    for c, name in enumerate(pose.capsule_names):
        if not name.startswith("leg y"):
            continue
        a, b = pose.capsule_a[0, c], pose.capsule_b[0, c]
        ax2.plot([a[1], b[1]], [a[2], b[2]], color=colours["y"], lw=16 * 72 / 90 / 2.2, solid_capstyle="round",
                 alpha=0.8)
    for ob, col in ((stock, "#ff9f40"), (fixture, "#8c564b")):
        lo, hi = ob.centre - ob.half, ob.centre + ob.half
        ax2.add_patch(Rectangle(
            (lo[1], lo[2]), hi[1] - lo[1], hi[2] - lo[2], color=col, alpha=0.6))
    for j, name in enumerate(pose.box_names):
        if name in ("platform", "spindle housing", "carriage y"):
            c, h = pose.box_centre[0, j], pose.box_half_mm[j]
            ax2.add_patch(Rectangle(
                (c[1] - h[1], c[2] - h[2]), 2 * h[1], 2 * h[2], fill=False, edgecolor="#555", lw=1.2))
    d = body.clearance(k, P, [fixture])[0]
    ax2.plot(P[0, 1], P[0, 2], "k*", ms=10)
    ax2.set_aspect("equal"); ax2.set_xlim(-160, 440); ax2.set_ylim(-140, 200)
    ax2.set_xlabel("y mm"); ax2.set_ylabel("z mm")
    ax2.set_title(f"side view: leg y's bars over a tall fixture near the +y face\n"
                  f"(gauge line at z = {P[0, 2]:.0f} mm: the body clears it by {d:.1f} mm"
                  f"{'' if d > 0 else ': it meets it'})", fontsize=9)
    fig.tight_layout()
    fig.savefig(OUT, dpi=90)
    print(OUT)


if __name__ == "__main__":
    main()
