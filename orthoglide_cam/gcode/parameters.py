"""Parameters (LinuxCNC's ``interp_namedparams`` and the numbered store): numbered #1..#5601,
global named #<_name>, local named #<name> per subroutine call, and the predefined ones that read
the machine state (#5420 position, #5221.. offsets, #<_x>, #<_metric> ...). Reads follow
LinuxCNC's rules; assignments to the parameters backing offsets change those offsets.
"""
from __future__ import annotations

import re

from ..errors import GCodeError
from .read import MAX_PARAMETER, LineReader
from .state import COORD_CODES, ROTARY, Setup

def _nine(xyz, abc, i: int) -> float:
    """The i-th of a stored position's nine parameters (X Y Z A B C U V W)."""
    return xyz[i] if i < 3 else (abc[i - 3] if i < 6 else 0.0)


# Parameters a subroutine call saves and gives its arguments in: #1..#30
CALL_ARGUMENTS = 30


class Params:
    def __init__(self, setup: Setup, error):
        self.setup = setup
        self.error = error                    # message -> GCodeError at the line executed
        self.numbered: dict[int, float] = {}
        self.globals: dict[str, float] = {}
        # local named parameters: the main program's, then one dict per active call (an M98
        # call shares its caller's: Fanuc-style parameters are global)
        self.scopes: list[dict[str, float]] = [{}]

    @property
    def call_level(self) -> int:
        return len(self.scopes) - 1

    # -- reading --------------------------------------------------------------------------
    def get(self, key, reader: LineReader) -> float:
        if isinstance(key, int):
            # the predefined ones are #5021 and up
            v = self.predefined_number(key) if key >= 5021 else None
            if v is not None:
                return v
            return self.numbered.get(key, 0.0)
        if key[:1] == "_":
            if key in self.globals:
                return self.globals[key]
            v = self.predefined_named(key)
            if v is not None:
                return v
            raise reader.error(f"Named parameter #<{key}> not defined")
        loc = self.scopes[-1]
        if key in loc:
            return loc[key]
        raise reader.error(f"Named parameter #<{key}> not defined")

    def exists(self, name: str) -> bool:
        if name.startswith("_"):
            return name in self.globals or self.predefined_named(name) is not None
        return name in self.scopes[-1]

    def predefined_number(self, k: int):
        s = self.setup
        # A, B, C (the 4th to 6th of each group of nine) are degrees, never scaled; they stay 0
        # on a machine without those axes (U, V, W: none has them)
        if 5420 <= k <= 5428:
            i = k - 5420
            if i < 3:
                return s.to_prog(s.pos)[i] / s.scale
            return s.abc_to_prog(s.abc)[i - 3] if i < 6 else 0.0
        if k == 5220:
            return float(s.cs + 1)
        if 5021 <= k <= 5029:
            i = k - 5021
            return s.pos[i] / s.scale if i < 3 else (s.abc[i - 3] if i < 6 else 0.0)
        if 5221 <= k <= 5400 and (k - 5221) % 20 < 10:
            n, i = divmod(k - 5221, 20)
            if n < 9:
                if i == 9:
                    return s.origins[n][3]
                return s.origins[n][i] if i < 3 else (s.origins_abc[n][i - 3] if i < 6 else 0.0)
        if 5161 <= k <= 5169:
            return _nine(s.g28, s.g28_abc, k - 5161)
        if 5181 <= k <= 5189:
            return _nine(s.g30, s.g30_abc, k - 5181)
        if k == 5210:
            return 1.0 if s.g92_enabled else 0.0
        if 5211 <= k <= 5219:
            return _nine(s.g92_stored, s.g92_abc_stored, k - 5211)
        if k == 5400:
            return float(s.tool)
        if 5401 <= k <= 5409:
            # the tool in the spindle's table offsets (LinuxCNC: X and Z; others 0)
            entry = s.tools.get(s.tool)
            if not entry or k > 5403:
                return 0.0
            return entry[{5401: 2, 5402: 3, 5403: 0}[k]] / s.scale
        return None

    def predefined_named(self, name: str):
        s = self.setup
        p = None
        if name in ("_x", "_y", "_z"):
            p = s.to_prog(s.pos)["xyz".index(name[1])] / s.scale
        elif name in ("_abs_x", "_abs_y", "_abs_z"):
            p = s.pos["xyz".index(name[-1])] / s.scale
        elif name in ("_a", "_b", "_c"):
            p = s.abc_to_prog(s.abc)[ROTARY.index(name[1])]
        elif name in ("_abs_a", "_abs_b", "_abs_c"):
            p = s.abc[ROTARY.index(name[-1])]
        elif name in ("_u", "_v", "_w"):
            p = 0.0
        return p if p is not None else {
            "_line": float(s.line_no),
            "_metric": 1.0 if s.metric else 0.0,
            "_imperial": 0.0 if s.metric else 1.0,
            "_absolute": 0.0 if s.incremental else 1.0,
            "_incremental": 1.0 if s.incremental else 0.0,
            "_inverse_time": 1.0 if s.feed_mode == 930 else 0.0,
            "_units_per_minute": 1.0 if s.feed_mode == 940 else 0.0,
            "_units_per_rev": 1.0 if s.feed_mode == 950 else 0.0,
            "_coord_system": COORD_CODES[s.cs],
            "_tool_offset": 1.0 if any(s.tlo) else 0.0,
            "_retract_r_plane": 0.0 if s.retract_old_z else 1.0,
            "_retract_old_z": 1.0 if s.retract_old_z else 0.0,
            "_spindle_on": 1.0 if s.spindle_dir else 0.0,
            "_spindle_cw": 1.0 if s.spindle_dir > 0 else 0.0,
            "_vmajor": 2.9, "_vminor": 0.0,   # the LinuxCNC version whose dialect this follows
            "_ccomp": 400.0, "_spindle_rpm_mode": 1.0, "_spindle_css_mode": 0.0,
            "_ijk_absolute_mode": 0.0 if s.arc_incremental else 1.0,
            "_lathe_diameter_mode": 0.0, "_lathe_radius_mode": 1.0, "_mist": 0.0,
            "_flood": 0.0, "_speed_override": 1.0, "_feed_override": 1.0,
            "_adaptive_feed": 0.0, "_feed_hold": 1.0,
            "_speed": s.speed, "_rpm": s.speed,
            "_feed": s.feed if s.feed_mode == 930 else s.feed_mm_min / s.scale,
            "_current_tool": float(s.tool), "_current_pocket": float(s.tool),
            "_selected_tool": float(s.selected_tool),
            "_selected_pocket": float(s.selected_tool),
            "_motion_mode": float(s.motion),
            "_plane": float(s.plane * 10),
            "_value": s.value, "_value_returned": s.value_returned,
            "_call_level": float(self.call_level),
            "_remap_level": 0.0,
            "_task": 0.0,
        }.get(name)

    # -- writing --------------------------------------------------------------------------
    def assign(self, assignments) -> None:
        """A line's ``#key = value`` settings, applied after the line was read."""
        for key, value in assignments:
            if isinstance(key, int):
                if 5161 <= key <= 5400 or 5420 <= key <= 5428:
                    if self.predefined_number(key) is not None and not (5161 <= key <= 5390):
                        raise self.error(f"Cannot set read-only parameter #{key}")
                    self._set_offset(key, value)
                else:
                    self.numbered[key] = value
            elif key.startswith("_"):
                if self.predefined_named(key) is not None and key not in self.globals:
                    raise self.error(f"Cannot set read-only parameter #<{key}>")
                self.globals[key] = value
            else:
                self.scopes[-1][key] = value

    def _set_offset(self, key, value):
        """Writing #5161.. #5390 changes the stored position/offset it backs (mm)."""
        s = self.setup
        # the A, B, C of an axis the machine has (i: 3 to 5 of nine)
        own = lambda i: 3 <= i < 6 and ROTARY[i - 3] in s.rotary      # noqa: E731
        if 5161 <= key <= 5163:
            s.g28[key - 5161] = value
        elif 5181 <= key <= 5183:
            s.g30[key - 5181] = value
        elif 5211 <= key <= 5213:
            s.g92_stored[key - 5211] = value
        elif 5161 <= key <= 5169 and own(key - 5161):
            s.g28_abc[key - 5164] = value
        elif 5181 <= key <= 5189 and own(key - 5181):
            s.g30_abc[key - 5184] = value
        elif 5211 <= key <= 5219 and own(key - 5211):
            s.g92_abc_stored[key - 5214] = value
        elif 5221 <= key <= 5400 and (key - 5221) % 20 < 10:
            n, i = divmod(key - 5221, 20)
            if n < 9 and (i < 3 or i == 9):
                s.origins[n][3 if i == 9 else i] = value
            elif n < 9 and own(i):
                s.origins_abc[n][i - 3] = value
        else:
            self.numbered[key] = value

    # -- subroutine calls -----------------------------------------------------------------
    def enter_call(self, args, shared_locals=False) -> dict:
        """A call begins: #1..#30 saved and set from the arguments (O-word calls), a new local
        scope; returns what ``leave_call`` restores."""
        self.scopes.append(self.scopes[-1] if shared_locals else {})
        if shared_locals:
            return {}
        saved = {k: self.numbered.pop(k) for k in list(self.numbered) if k <= CALL_ARGUMENTS}
        for i, v in enumerate(args[:CALL_ARGUMENTS]):
            self.numbered[i + 1] = v
        return saved

    def leave_call(self, saved: dict, shared_locals=False) -> None:
        self.scopes.pop()
        if shared_locals:
            return
        for k in [k for k in self.numbered if k <= CALL_ARGUMENTS]:
            del self.numbered[k]
        self.numbered.update(saved)

    def set_returned(self, value: float | None) -> None:
        """What an O-word return or endsub leaves in #<_value> / #<_value_returned>."""
        s = self.setup
        s.value = 0.0 if value is None else value
        s.value_returned = 0.0 if value is None else 1.0
        self.globals["_value"] = s.value
        self.globals["_value_returned"] = s.value_returned

    # -- message text ---------------------------------------------------------------------
    _PARAM_IN_TEXT = re.compile(r"%(?:d|l?f|\.(\d)l?f) ?|#(<[^>]+>|\d+)")

    def substitute(self, txt: str, reader: LineReader) -> str:
        """Parameter values into a message, with LinuxCNC's %d, %f (4 decimals), %.Nf."""
        fmt = [".6f"]

        def repl(m):
            g = m.group(2)
            if g is None:   # a format for the parameters that follow
                spec = m.group(0).strip()
                fmt[0] = "d" if spec == "%d" else (f".{m.group(1)}f" if m.group(1) else ".4f")
                return ""
            key = g[1:-1].replace(" ", "").lower() if g.startswith("<") else int(g)
            try:
                if isinstance(key, int) and not 1 <= key <= MAX_PARAMETER:
                    return m.group(0)
                v = self.get(key, reader)
            except GCodeError:
                return "######"
            if abs(v) < 5e-7:
                v = 0.0        # no "-0.000000" from rounding noise
            return str(int(round(v))) if fmt[0] == "d" else format(v, fmt[0])
        return self._PARAM_IN_TEXT.sub(repl, txt)
