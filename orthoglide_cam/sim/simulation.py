"""The simulation's entry points on any machine: ``check_fit`` and ``simulate``. Where the
kinematics places the part (``Kinematics.places_part``: a rotary table turns it under the tool)
the program's coordinates are the part frame and both run there (``table``); elsewhere the
program frame is placed by the program origin and the tool keeps its axis (``fit``,
``removal``). The one module that imports both: neither imports it, nor the other.
"""
from __future__ import annotations

from ..checks.findings import Finding
from ..machine import Machine
from . import fit, removal, table
from .stock import Stock


def check_fit(stock, machine: Machine, motions=None, files=None) -> list[Finding]:
    """STOCK_OUTSIDE_CUBE when the stock (or the machine file's fixture box), placed by the program
    origin, is not inside the cube; the overhang per face of the machine's cube, mm. On a table
    machine at every table orientation the program visits (``table.check_fit``, which needs
    the ``motions``)."""
    if machine.kinematics.places_part:
        return table.check_fit(stock, machine, motions, files)
    return fit.check_fit(stock, machine)


def simulate(motions, tools: dict, stock, machine: Machine | None = None, **options) -> removal.SimResult:
    """Cut ``stock`` (a ``Stock``, or a box) with every motion and check the moments that matter:
    ``removal.simulate``, whose keyword ``options`` these are; on a machine whose kinematics places
    the part, in the part frame (``table.simulate``)."""
    if not isinstance(stock, Stock):
        stock = Stock.from_box(stock)
    if machine is not None and machine.kinematics.places_part:
        # the tool turns relative to the part: the removal and its checks in the part frame
        return table.simulate(motions, tools, stock, machine, **options)
    return removal.simulate(motions, tools, stock, machine, **options)
