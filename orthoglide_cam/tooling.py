"""Which tools a job knows, from every place a machinist may have described them.

Kept apart from ``job`` so that ``--canon`` (which needs the tool table for G43 and M6, but not the
planner or the simulation) starts quickly.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import canon, stock as stocksim
from .findings import WARNING, Finding
from .machine import Tool
from .tooltable import TableTool, read_tbl


def sidecar(path: Path) -> Path | None:
    """``PART.camotics.json`` beside a program: the tools and stock its author used."""
    p = path.with_name(path.stem + ".camotics.json")
    return p if p.exists() else None


def resolve_tools(opts, path: Path) -> dict[int, Tool]:
    """Machine tool table, then the sidecar, the .tbl (flat cutters of its diameters, for tools not
    known yet), then --tool, later ones winning."""
    tools = dict(opts.machine.tools)
    side = sidecar(path)
    if side is not None:
        tools.update(stocksim.tools_from_camotics(side))
    if opts.tool_table:
        for n, t in stocksim.tools_from_tbl(opts.tool_table).items():
            tools.setdefault(n, t)
    for spec in opts.tools:
        t = stocksim.parse_tool_option(spec)
        tools[t.number] = t
    return tools


ASSUMED_TOOL = dict(shape="flat", diameter_mm=6.0)


def with_assumed_tools(tools: dict[int, Tool], moves: np.ndarray, findings: list) -> dict[int, Tool]:
    """Tools the program cuts with but nobody described: simulate a 6 mm flat end mill, and say so
    (a verifier that refuses to run without a tool table helps no one at the machine)."""
    cutting = moves[np.isin(moves["kind"], (canon.FEED, canon.ARC))]
    used = sorted({int(t) for t in np.unique(cutting["tool"])})
    missing = [t for t in used if t not in tools]
    if missing and len(tools) == 1 and used == missing and len(used) == 1:
        return tools          # one tool given, one used: the simulation takes the only tool
    out = dict(tools)
    for t in missing:
        out[t] = Tool(number=t, **ASSUMED_TOOL)
        findings.append(Finding(WARNING, "TOOL_ASSUMED", None,
                                f"no description of tool T{t}: simulated as a {ASSUMED_TOOL['diameter_mm']:g} mm "
                                f"flat end mill (give it with --tool {t}:SHAPE:DIAMETER, a machine file or "
                                f"PART.camotics.json)"))
    return out


def interpreter_tool_table(opts, tools: dict[int, Tool]) -> dict:
    """What M6/G43 need: every known tool, with the .tbl's length offsets where given."""
    table = {n: TableTool(number=n, pocket=n, diameter_mm=t.diameter_mm) for n, t in tools.items()}
    if opts.tool_table:
        table.update(read_tbl(opts.tool_table))
    return table
