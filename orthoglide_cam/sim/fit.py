"""The fit check (STOCK_OUTSIDE_CUBE) on a machine whose program frame is placed by the program
origin: the stock and the machine file's fixture box, placed there, must lie inside the workspace
cube. It needs no simulation; a table machine's fit (at every table orientation) is
``table.check_fit``, and ``simulation.check_fit`` chooses between the two.
"""
from __future__ import annotations

import numpy as np

from ..checks.findings import ERROR, WARNING, Finding
from ..machine import Machine
from .stock import Stock

FACE_NAMES = ("-X", "+X", "-Y", "+Y", "-Z", "+Z")


def fit_points(stock) -> np.ndarray:
    """The stock's points the fit is judged on (program frame): a mesh's vertices, a box's corners."""
    box = stock.box_mm if isinstance(stock, Stock) else np.asarray(stock, float).reshape(6)
    if isinstance(stock, Stock) and stock.solid is not None and stock.source not in ("box", "auto", "--stock"):
        # manifold3d's own vertices (trimesh's import alone took 0.5-1 s of a short job)
        return np.array(stock.solid.to_mesh64().vert_properties, dtype=float)[:, :3]
    return np.array([[box[i], box[j], box[k]] for i in (0, 3) for j in (1, 4) for k in (2, 5)], float)


def check_fit(stock, machine: Machine) -> list[Finding]:
    """STOCK_OUTSIDE_CUBE when the stock (or the machine file's fixture box), placed by the program
    origin, is not inside the cube; the overhang per face of the machine's cube, mm."""
    out = []
    objects = [("stock", stock)] if stock is not None else []
    if machine.fixture_box_mm is not None:
        objects.append(("fixture", np.asarray(machine.fixture_box_mm, float)))
    for what, obj in objects:
        P = machine.to_machine(fit_points(obj), 0.0)
        lo, hi = P.min(0), P.max(0)
        over = np.concatenate([np.maximum(machine.cube_min - lo, 0.0), np.maximum(hi - machine.cube_max, 0.0)])
        over = over[[0, 3, 1, 4, 2, 5]]         # -X, +X, -Y, +Y, -Z, +Z
        if np.all(over <= 1e-6):
            continue
        faces = ", ".join(f"{n} {v:.3f} mm" for n, v in zip(FACE_NAMES, over) if v > 1e-6)
        text = (f"the {what} does not fit in the workspace cube once placed at the program origin "
                f"{np.array2string(machine.program_origin, precision=3)} mm; overhang past the "
                f"cube's faces (machine frame): {faces}")
        if isinstance(obj, Stock) and obj.assumed:
            # the path itself is checked against the cube (OUT_OF_WORKSPACE); a guessed box around it
            # says nothing certain about the material
            out.append(Finding(WARNING, "STOCK_OUTSIDE_CUBE", None,
                               text + f"; a warning, not an error: it rests on {obj.assumed} (give the "
                                      f"real stock with --stock or PART.camotics.json)"))
        else:
            out.append(Finding(ERROR, "STOCK_OUTSIDE_CUBE", None, text))
    return out
