"""``--origin best``: program zero where the machine is best conditioned along the path.

The Orthoglide's condition number kappa (psi_1 / psi_3 of its Jacobian) is 1 at the isotropic
point and grows toward the cube's faces; with it grow the amplification of joint errors into tool
errors and the loss of stiffness. Where the part goes is free within the origins that keep the
path and the stock in the cube, and the search takes the one whose worst kappa along the path is
least: a grid over that box, then a pattern search about its best points down to
``MIN_STEP_MM``, on the path's own points (the reach check's piece ends: ``SEARCH_POINTS`` of
them, with the whole path's worst at the origins found added until their maximum is the whole
path's); the candidates, the cube centre and ``--origin auto``'s placement are then checked
for real (the reach check on every point, the stock's and the fixture's fit, the machine's body
clear of them along TOPP-RA's timing: ``checks.body``; when the body rules out every searched
origin, the grid's next best ones in order) and timed by TOPP-RA, and the fitting one with the
least kappa max wins, the shorter cycle within ``KAPPA_TIE`` of it. So it is never
worse conditioned than the centre or ``auto`` where those fit. On a machine whose kappa is 1
everywhere (the Cartesian one) the cycle time decides.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRID = 9                 # points per axis of the coarse grid over the box of fitting origins
SEARCH_POINTS = 3000     # path points the search evaluates kappa on (the real check takes all)
MIN_STEP_MM = 0.5        # the pattern search stops at this step
REFINED = 4              # grid points refined and confirmed
KAPPA_TIE = 2e-3         # kappa maxima within this share are a tie, the cycle time decides
ACTIVE_ROUNDS = 4        # searches redone with the worst points of the whole path added
ACTIVE_POINTS = 200      # ... this many of them per origin found
BODY_FALLBACK = 40       # grid origins tried, best conditioned first, when the body rules out the search's


@dataclass
class Trial:
    """One placement, checked: where program zero goes and what the machine has there."""
    name: str                 # "centre", "auto", "best"
    machine: object
    reach: object
    fits: bool                # the path in reach, the stock in the cube, the body clear
    cycle_time_s: float | None = None
    body_clearance_mm: float | None = None   # the body's least to the fixture, table, other legs (None: not checked)

    def to_json(self) -> dict:
        r = self.reach
        k = self.machine.kinematics
        where = ({"part_offset_mm": np.asarray(k.part_offset_mm, float).tolist()} if k.places_part
                 else {"origin_mm": self.machine.program_origin.tolist()})
        return {**where, "fits": self.fits,
                "kappa_max": r.kappa_max, "psi_min": r.psi_min, "psi_max": r.psi_max,
                "min_margin_mm": r.min_margin_mm, "cycle_time_s": self.cycle_time_s,
                "body_clearance_mm": self.body_clearance_mm}


def origin_box(reach, machine, stock=None):
    """(lo, hi) of the program origins (machine frame) that keep the path's checked extent and
    the stock's inside the cube (``reach.origin_range``), or None when they are wider than the
    cube along an axis."""
    from .reach import origin_range
    if reach.extent_mm is None:
        return None
    o_lo, o_hi, _, _ = origin_range(reach, machine, stock)
    if np.any(o_lo > o_hi + 1e-9):
        return None
    return o_lo, np.maximum(o_hi, o_lo)


def path_points(reach, machine) -> np.ndarray:
    """The path's points relative to program zero (machine axes): the reach check's piece ends."""
    P = np.unique(np.asarray(reach.pieces_mm, float).reshape(-1, 3), axis=0)
    return P - machine.program_origin


def subsample(rel, n: int = SEARCH_POINTS) -> np.ndarray:
    """At most n of the points, evenly taken, and the extreme ones along each axis."""
    if len(rel) <= n:
        return rel
    keep = np.unique(np.concatenate([np.linspace(0, len(rel) - 1, n).astype(int),
                                     np.argmin(rel, axis=0), np.argmax(rel, axis=0)]))
    return rel[keep]


def kappa_max(machine, rel, origins) -> np.ndarray:
    """The largest kappa over the points ``rel`` (relative to program zero) with program zero at
    each of ``origins`` (K, 3); inf where a point leaves the IK domain."""
    origins = np.atleast_2d(origins)
    out = np.empty(len(origins))
    for k, o in enumerate(origins):
        with np.errstate(invalid="ignore", divide="ignore"):
            kap = machine.condition_number(rel + o)
        out[k] = np.inf if not np.all(np.isfinite(kap)) else float(kap.max(initial=1.0))
    return out


def search(machine, all_rel, box, rounds: int = ACTIVE_ROUNDS) -> np.ndarray:
    """Origins (K, 3) the search ends at: the ``REFINED`` best of the grid, each refined, on a
    subsample of the path's points; the points worst conditioned at the origins found are added
    and the search redone until the subsample's kappa max is the whole path's (to 1e-4)."""
    rel = subsample(all_rel)
    for _ in range(rounds):
        found = _search(machine, rel, box)
        worst, done = [], True
        for o in found:
            with np.errstate(invalid="ignore", divide="ignore"):
                kap = np.nan_to_num(machine.condition_number(all_rel + o), nan=np.inf)
            if kap.max() > kappa_max(machine, rel, o)[0] * (1 + 1e-4):
                done = False
                worst.append(all_rel[np.argsort(-kap)[:ACTIVE_POINTS]])
        if done:
            return found
        rel = np.unique(np.concatenate([rel, *worst]), axis=0)
    return found


def _grid(box):
    lo, hi = box
    axes = [np.linspace(lo[i], hi[i], GRID) if hi[i] - lo[i] > 1e-9 else np.array([lo[i]]) for i in range(3)]
    return axes, np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _grid_by_kappa(machine, rel, box) -> np.ndarray:
    """The coarse grid's origins, best conditioned first (finite kappa only)."""
    _, grid = _grid(box)
    score = kappa_max(machine, rel, grid)
    order = np.argsort(score, kind="stable")
    return grid[order[np.isfinite(score[order])]]


def grid_and_refine(score, box) -> list:
    """The coarse grid over ``box`` scored by ``score`` (origins (K, 3) -> (K,), inf where none
    fits), then a pattern search about its ``REFINED`` best down to ``MIN_STEP_MM``: the points
    it ends at."""
    lo, hi = box
    axes, grid = _grid(box)
    values = score(grid)
    step0 = np.array([(hi[i] - lo[i]) / (GRID - 1) if len(axes[i]) > 1 else 0.0 for i in range(3)]) / 2
    out = []
    for g in np.argsort(values, kind="stable")[:REFINED]:
        o, best, step = grid[g].copy(), values[g], step0.copy()
        while step.max() >= MIN_STEP_MM:
            moved = False
            for i in np.flatnonzero(step > 0):
                for sgn in (-1.0, 1.0):
                    c = o.copy()
                    c[i] = np.clip(c[i] + sgn * step[i], lo[i], hi[i])
                    v = score(c[None])[0]
                    if v < best - 1e-12:
                        o, best, moved = c, v, True
            if not moved:
                step = step / 2
        out.append(np.round(o, 3))
    return out


def _search(machine, rel, box) -> np.ndarray:
    """Origins (K, 3) the search ends at: the ``REFINED`` best of the grid, each refined."""
    found = grid_and_refine(lambda origins: kappa_max(machine, rel, origins), box)
    return np.unique(np.array(found), axis=0) if found else np.zeros((0, 3))


def _checked_trial(name, m, r, fits, motions, stock, program, tools) -> Trial:
    """A placement that keeps the path in reach and the stock in the cube (``fits``), checked for
    the machine's body and then timed: the body first, on the tool path alone (TOPP-RA follows
    it exactly), so a placement it rules out is not timed; TOPP-RA plans the same tool path with
    the same reach check."""
    from . import body
    from ..path import toolpath as tpmod
    from ..timing import plan as planmod
    t = clear = None
    if fits:
        tp = tpmod.build(motions, m, program=program)
        b = body.check_path(tp, 0.0, m, stock, tools)
        if b.modelled:
            clear, fits = b.least_to_facts_mm, not b.findings
        if fits:
            t = planmod.plan(motions, m, program=program, toolpath=tp, reach=r).cycle_time_s
    return Trial(name, m, r, fits, t, clear)


def _winner(tried):
    """The fitting trial with the least kappa max, the shortest cycle within ``KAPPA_TIE`` of it,
    as "best"; None when none fits."""
    fitting = [t for t in tried if t.fits and t.reach.kappa_max is not None]
    if not fitting:
        return None
    least = min(t.reach.kappa_max for t in fitting)
    tied = [t for t in fitting if t.reach.kappa_max <= least * (1.0 + KAPPA_TIE)]
    win = min(tied, key=lambda t: (t.cycle_time_s, t.reach.kappa_max))
    return Trial("best", win.machine, win.reach, True, win.cycle_time_s, win.body_clearance_mm)


def best_placement(motions, reach, machine, stock, auto_machine, *, program=None, files=None, tools=None):
    """``reach``: the check of the path at ``machine`` (the centre). The placements tried,
    checked and timed: {"centre", "auto", "best"} -> ``Trial`` ("best"
    the winner: one of the searched origins, or the centre or auto where they do better), or
    None when no origin keeps the path and the stock's extents in the cube. A placement fits
    when, besides, the machine's body keeps clear of the stock's box, the fixture, the table and
    itself along TOPP-RA's timing (``checks.body``, where the kinematics models its body)."""
    from . import reach as reachmod
    from ..sim.simulation import check_fit
    box = origin_box(reach, machine, stock)
    if box is None:
        return None
    rel = path_points(reach, machine)

    def trial(name, m, r=None):
        r = r if r is not None else reachmod.check(motions, m, files=files)
        fits = r.inside and not (stock is not None and check_fit(stock, m))
        return _checked_trial(name, m, r, fits, motions, stock, program, tools)

    trials = [trial("centre", machine, reach)]
    if auto_machine is not None:
        trials.append(trial("auto", auto_machine))
    found = [trial("searched", machine.with_origin(o)) for o in search(machine, rel, box)]
    if not any(t.fits for t in found):
        # the best conditioned origins do not fit (the body meets the fixture there, say): the
        # grid's next best, in order, until one fits
        for o in _grid_by_kappa(machine, subsample(rel), box)[:BODY_FALLBACK]:
            t = trial("searched", machine.with_origin(o))
            found.append(t)
            if t.fits:
                break
    out = {t.name: t for t in trials}
    win = _winner(trials + found)
    if win is not None:
        out["best"] = win
    return out


def _figures(t) -> str:
    r = t.reach
    return (f"kappa max {r.kappa_max:.3f}, psi [{r.psi_min:.3f}, {r.psi_max:.3f}]"
            + (f", cycle {t.cycle_time_s:.2f} s" if t.cycle_time_s is not None else "")
            + (f", body {t.body_clearance_mm:.1f} mm clear" if t.body_clearance_mm is not None else "")
            if r.kappa_max is not None else "no figures")


def describe(trials) -> str:
    """The summary's line: where program zero (on a table machine: the part) went and how it
    compares."""
    from ..path.frames import at_machine
    b = trials["best"]
    if "given" in trials:
        g = trials["given"]
        off = ", ".join(f"{v:.3f}" for v in b.machine.kinematics.part_offset_mm)
        return (f"the part placed on the table at table.part_offset_mm = [{off}] (--origin best): {_figures(b)} "
                f"(TOPP-RA); the machine file's place: {_figures(g)}" + ("" if g.fits else " (does not fit)"))
    others = "; ".join(f"{n} {_figures(trials[n])}" + ("" if trials[n].fits else " (does not fit)")
                       for n in ("centre", "auto") if n in trials)
    return (f"program zero placed at {at_machine(b.machine.program_origin)} (--origin best): {_figures(b)} "
            f"(TOPP-RA); {others}")


# ------------------------------------------------------------------- on a rotary table
def best_part_offset(motions, reach, machine, stock, *, program=None, files=None) -> dict:
    """On a machine whose kinematics places the part (a rotary table): the part's place on the
    table, ``table.part_offset_mm``, where the path is best conditioned. The table turns the
    part, so an offset is no translation of the machine-frame path: each candidate is scored
    whole, on the path's controlled coordinates (``reach.table_segments``' ends, ``SEARCH_POINTS``
    of them), kappa max where every point is in reach (the cube, the strokes, psi), over a box of
    a cube's side about the machine file's offset: the coarse grid, then the pattern search
    about its ``REFINED`` best. The winners are checked for real (the reach check on every
    point, the stock's and fixture's fit at every orientation the program visits, the body clear
    of them) and timed by TOPP-RA; {"given", "best"} -> ``Trial`` (no "best" where none fits)."""
    from dataclasses import replace as dc_replace

    from . import reach as reachmod
    from ..sim.simulation import check_fit
    kin = machine.kinematics
    seg = reachmod.table_segments(motions, machine)
    X = np.unique(np.concatenate([np.c_[seg.start, seg.start_angles], np.c_[seg.end, seg.end_angles]]), axis=0)
    X = subsample(X)
    given = np.asarray(kin.part_offset_mm, float)

    def score(offsets) -> np.ndarray:
        out = np.empty(len(offsets))
        for i, o in enumerate(np.atleast_2d(offsets)):
            k = dc_replace(kin, part_offset_mm=np.asarray(o, float))
            with np.errstate(invalid="ignore", divide="ignore"):
                ok = not np.any(k.reachability(X))
                out[i] = float(k.condition_number(X).max()) if ok else np.inf
        return out

    def at(o):
        return machine.replace(kinematics=dc_replace(kin, part_offset_mm=np.asarray(o, float),
                                                     part_offset_assumed=False))

    def trial(name, m, r=None):
        r = r if r is not None else reachmod.check(motions, m, files=files)
        fits = r.inside and not check_fit(stock, m, motions, files)
        # the body clear of the part and the fixture the table turns
        return _checked_trial(name, m, r, fits, motions, stock, program, None)

    side = kin.cube_max - kin.cube_min
    found = grid_and_refine(score, (given - side / 2, given + side / 2))
    out = {"given": trial("given", machine, reach)}
    win = _winner([out["given"]] + [trial("searched", at(o)) for o in (np.unique(np.array(found), axis=0)
                                                                         if found else [])])
    if win is not None:
        out["best"] = win
    return out
