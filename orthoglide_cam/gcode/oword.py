"""Program flow (LinuxCNC's ``interp_o_word``): O-word subroutines (sub/endsub/return/call, in
this file or NAME.ngc on the search path), if/elseif/else/endif, while, do-while, repeat,
break/continue, Fanuc-style M98/M99 subroutines, and the bound on runaway loops.

Lines are never held in memory: a loop jumps back by seeking the program file to where its
body starts, a false branch is skipped by reading ahead for its label.
"""
from __future__ import annotations

import os
import re

from .read import Line, ascii_lower

# LinuxCNC's limit on nested subroutine calls
MAX_CALL_DEPTH = 64

_OWORD_HEAD = re.compile(r"^/?(?:n[0-9.]+)?o(<[^>]*>|[0-9]+|\[)([a-z]*)")


def _close_for_oword(text: str) -> str:
    """Cheap close of a line (comments, spaces, case) to recognise O-word headers."""
    if "(" in text:
        text = re.sub(r"\([^)]*\)", "", text)
    return ascii_lower(text.split(";", 1)[0].replace(" ", "").replace("\t", ""))


class Frame:
    """A subroutine activation: where to come back to and what it owns."""
    __slots__ = ("name", "source", "return_to", "saved_numbered", "blocks", "fanuc",
                 "repeats", "start", "iterations", "autorestore")

    def __init__(self, name, source, return_to, saved_numbered, fanuc=False):
        self.fanuc = fanuc
        self.autorestore = None
        self.name = name
        self.source = source
        self.return_to = return_to          # (source, (offset, lineno)) of the caller
        self.saved_numbered = saved_numbered
        self.blocks: dict = {}             # label -> loop bookkeeping
        self.iterations = 0


class OWords:
    """The call stack and loop bookkeeping of one run; ``it`` is the interpreter (its source,
    reader, parameters, output and errors)."""

    def __init__(self, it):
        self.it = it
        self.frames: list[Frame] = []
        self.subs: dict = {}               # name -> (path, (offset, lineno))
        self.main_blocks: dict = {}
        self.labels: dict = {}

    def _blocks(self):
        return self.frames[-1].blocks if self.frames else self.main_blocks

    # -- one O-word line ------------------------------------------------------------------
    def execute(self, line: Line):
        it = self.it
        label, kw, args = line.oword
        key = label
        if kw == "fanuc":
            # a bare O-number line: a program title in the flow, the start of a Fanuc-style
            # subroutine for M98 P<number>
            self.subs.setdefault(("fanuc", key), (it.source.path, it.source.tell()))
            return
        if kw == "sub":
            if self.frames:
                raise it.error("Nested subroutine definition")
            self.subs[key] = (it.source.path, it.source.tell())
            self._skip_to(key, ("endsub",), defining_sub=True)
            return
        if kw in ("endsub", "return") and self.frames and self.frames[-1].fanuc:
            raise it.error("Fanuc 'O....' subroutine definition must end with 'M99'")
        if kw == "return" and self.frames:
            # LinuxCNC accepts a return labelled like an enclosing block of the subroutine
            self._return(args)
            return
        if kw in ("endsub", "return"):
            if not self.frames or self.frames[-1].name != key:
                if not self.frames:
                    raise it.error(f"{kw} o<{key}> outside a subroutine"
                                   if kw == "return" else
                                   f"o<{key}> endsub without a matching sub")
                raise it.error(f"{kw} label o<{key}> does not match the running subroutine "
                               f"o<{self.frames[-1].name}>")
            self._return(args)
            return
        if kw == "call":
            self._call(key, args)
            return
        blocks = self._blocks()
        if kw in ("if", "while", "do", "repeat"):
            self._check_label_unique(key, kw, line)
        if kw == "if":
            if args[0] != 0.0:
                blocks[("if", key)] = True          # a branch is being taken
            else:
                self._skip_if(key)
            return
        if kw in ("elseif", "else"):
            # reached after a taken branch: skip to endif
            self._skip_to(key, ("endif",))
            return
        if kw == "endif":
            return
        line_no = it.setup.line_no
        if kw == "do":
            blocks[("loop", key)] = ["do", it.source.tell(), line_no, 0]
            return
        if kw == "while":
            loop = blocks.get(("loop", key))
            if loop is not None and loop[0] == "do":
                if args[0] != 0.0:
                    self._loop_back(loop, key)
                else:
                    del blocks[("loop", key)]
                return
            if args[0] != 0.0:
                if loop is None or loop[0] != "while":
                    blocks[("loop", key)] = ["while", it.line_start, line_no, 0]
                return
            blocks.pop(("loop", key), None)
            self._skip_to(key, ("endwhile",))
            return
        if kw == "endwhile":
            loop = blocks.get(("loop", key))
            if loop is None or loop[0] != "while":
                raise it.error(f"endwhile o<{key}> without a matching while")
            self._loop_back(loop, key)
            return
        if kw == "repeat":
            n = int(round(args[0]))
            if n <= 0:
                self._skip_to(key, ("endrepeat",))
                return
            blocks[("loop", key)] = ["repeat", it.source.tell(), line_no, 0, n]
            return
        if kw == "endrepeat":
            loop = blocks.get(("loop", key))
            if loop is None or loop[0] != "repeat":
                raise it.error(f"endrepeat o<{key}> without a matching repeat")
            loop[4] -= 1
            if loop[4] > 0:
                self._loop_back(loop, key)
            else:
                del blocks[("loop", key)]
            return
        if kw == "break":
            loop = blocks.pop(("loop", key), None)
            if loop is None:
                raise it.error(f"break o<{key}> outside a loop with that label")
            end = {"while": ("endwhile",), "repeat": ("endrepeat",), "do": ("while",)}[loop[0]]
            self._skip_to(key, end)
            return
        if kw == "continue":
            loop = blocks.get(("loop", key))
            if loop is None:
                raise it.error(f"continue o<{key}> outside a loop with that label")
            if loop[0] == "repeat":
                loop[4] -= 1
                if loop[4] <= 0:
                    del blocks[("loop", key)]
                    self._skip_to(key, ("endrepeat",))
                    return
            self._loop_back(loop, key)
            return
        raise it.error(f"Unknown o-word keyword {kw}")

    def _check_label_unique(self, key, kw, line):
        """LinuxCNC: a label opens one block only, within a file and subroutine."""
        it = self.it
        line_no = it.setup.line_no
        scope = (it.source.path, self.frames[-1].name if self.frames else None, key)
        seen = self.labels.setdefault(scope, (line_no, kw))
        if seen[0] != line_no:
            loop = self._blocks().get(("loop", key))
            if kw == "while" and loop is not None and loop[0] == "do":
                return    # the closing while of a do loop
            raise it.error(f"duplicate O-word label: '{line.text.strip()}' - defined in "
                           f"line {seen[0]}")

    # -- loops ----------------------------------------------------------------------------
    def _loop_back(self, loop, key):
        it = self.it
        loop[3] += 1
        if loop[3] > it.max_loop_iterations:
            raise it.error(f"Loop o<{key}> ran more than {it.max_loop_iterations} times "
                           "(runaway loop? see max_loop_iterations)")
        it.source.seek(loop[1])

    def _skip_if(self, key):
        """Condition false: find the next elseif/else/endif with this label and act on it."""
        while True:
            kw, line = self._skip_to(key, ("elseif", "else", "endif"), want_line=True)
            if kw == "elseif":
                lab, _, args = line.oword
                if args[0] != 0.0:
                    return
                continue
            return

    def _skip_to(self, key, keywords, defining_sub=False, want_line=False):
        """Read lines without executing until an O-word with this label and keyword."""
        it = self.it
        s = it.setup
        start_line = s.line_no
        while True:
            it.line_start = it.source.tell()
            text = it.source.readline()
            if text is None:
                s.line_no = start_line
                if defining_sub:
                    raise it.error(f"File ended inside the definition of o<{key}> sub")
                raise it.error(f"File ended while looking for o<{key}> "
                               f"{'/'.join(keywords)}")
            s.line_no = it.source.lineno
            it.count_lines(1)
            closed = _close_for_oword(text)
            m = _OWORD_HEAD.match(closed)
            if not m:
                continue
            lab_txt, kw = m.group(1), m.group(2)
            if defining_sub and kw == "sub":
                raise it.error("Nested subroutine definition")
            if lab_txt == "[":
                continue
            lab = lab_txt[1:-1] if lab_txt.startswith("<") else int(lab_txt)
            if lab != key or kw not in keywords:
                continue
            if want_line:
                line = it.reader.read(text, s.line_no) if kw == "elseif" else None
                return kw, line
            return kw

    # -- finding subroutines --------------------------------------------------------------
    def _find_sub(self, key):
        it = self.it
        if key in self.subs:
            return self.subs[key]
        # a sub defined further down the current file (LinuxCNC allows subs after main)
        src = it.source
        here = src.tell()
        line_no = it.setup.line_no
        found = None
        while True:
            text = src.readline()
            if text is None:
                break
            m = _OWORD_HEAD.match(_close_for_oword(text))
            if m and m.group(2) in ("sub", ""):
                lab_txt = m.group(1)
                lab = lab_txt[1:-1] if lab_txt.startswith("<") else (
                    int(lab_txt) if lab_txt.isdigit() else None)
                if lab == key:
                    found = (src.path, src.tell(), m.group(2))
                    break
        src.seek(here)
        it.setup.line_no = line_no
        if found:
            if found[2] == "":
                raise it.error("Fanuc 'O....' subroutine must be called with 'M98'")
            return found[:2]
        # a file NAME.ngc on the search path holding the subroutine
        for d in it.search_path:
            p = os.path.join(d, f"{key}.ngc")
            if not os.path.isfile(p):
                continue
            lib = it.open(p)
            lib.rewind()
            while True:
                text = lib.readline()
                if text is None:
                    break
                m = _OWORD_HEAD.match(_close_for_oword(text))
                if m and m.group(2) == "sub":
                    lab_txt = m.group(1)
                    lab = lab_txt[1:-1] if lab_txt.startswith("<") else lab_txt
                    if str(lab) == str(key):
                        found = (lib.path, lib.tell())
                        break
            if found:
                self.subs[key] = found
                return found
            raise it.error(f"File {p} does not define o<{key}> sub")
        return None

    def _find_fanuc(self, key):
        """Location after the bare 'O<key>' line, searching forward in the current file."""
        it = self.it
        if ("fanuc", key) in self.subs:
            return self.subs[("fanuc", key)]
        src = it.source
        here, line_no = src.tell(), it.setup.line_no
        found = kind = None
        while True:
            text = src.readline()
            if text is None:
                break
            m = _OWORD_HEAD.match(_close_for_oword(text))
            if m and m.group(1).isdigit() and int(m.group(1)) == key and \
                    m.group(2) in ("", "sub"):
                found, kind = (src.path, src.tell()), m.group(2)
                break
        src.seek(here)
        it.setup.line_no = line_no
        if found is None:
            raise it.error(f"Failed to find sub 'O{key}' before EOF")
        if kind == "sub":
            raise it.error("'O.... sub' subroutine must be called with 'O.... call'")
        self.subs[("fanuc", key)] = found
        return found

    # -- calls and returns ----------------------------------------------------------------
    def _enter(self, frame: Frame, path, pos):
        it = self.it
        self.frames.append(frame)
        frame.source = it.open(path)
        it.jump(frame.source, pos)

    def _call(self, key, args):
        it = self.it
        if len(self.frames) >= MAX_CALL_DEPTH:
            raise it.error(f"Too many nested subroutine calls (more than {MAX_CALL_DEPTH})")
        if isinstance(key, int) and ("fanuc", key) in self.subs and key not in self.subs:
            raise it.error("Fanuc 'O....' subroutine must be called with 'M98'")
        where = self._find_sub(key)
        if where is None:
            raise it.error(f"Unable to open file <{key}.ngc>: subroutine o<{key}> is not "
                           "defined and not found on the search path")
        path, pos = where
        saved = it.params.enter_call(args)
        frame = Frame(key, None, (it.source, it.source.tell()), saved)
        it.setup.value_returned = 0.0
        self._enter(frame, path, pos)

    def _return(self, args):
        it = self.it
        frame = self.frames.pop()
        if frame.autorestore is not None:
            it.restore_modal(frame.autorestore)
        it.params.leave_call(frame.saved_numbered)
        it.params.set_returned(args[0] if args else None)
        it.jump(*frame.return_to)

    def m98(self, w):
        it = self.it
        if "p" not in w:
            raise it.error("Found 'm98' code with no P-word")
        p = w["p"]
        if p != int(p) or p < 0:
            raise it.error("M98 P-word must be a program number")
        repeats = w.get("l", 1)
        if repeats != int(repeats) or repeats < 0:
            raise it.error("M98 L-word must be a non-negative repeat count")
        if repeats == 0:
            return
        if len(self.frames) >= MAX_CALL_DEPTH:
            raise it.error(f"Too many nested subroutine calls (more than {MAX_CALL_DEPTH})")
        path, pos = self._find_fanuc(int(p))
        # Fanuc-style: parameters are global, nothing saved or restored
        it.params.enter_call((), shared_locals=True)
        frame = Frame(("fanuc", int(p)), None, (it.source, it.source.tell()), {}, fanuc=True)
        frame.repeats = int(repeats)
        frame.start = pos
        self._enter(frame, path, pos)

    def m99(self) -> bool:
        """M99 ends a Fanuc-style subroutine (or repeats it); False when no subroutine runs
        (M99 then ends the main program, as LinuxCNC's standalone interpreter does)."""
        it = self.it
        if not self.frames:
            return False
        frame = self.frames[-1]
        if not frame.fanuc:
            raise it.error("'O.... endsub' or 'O.... return' must follow 'O.... sub' "
                           "subroutine definition")
        frame.repeats -= 1
        if frame.repeats > 0:
            frame.iterations += 1
            if frame.iterations > it.max_loop_iterations:
                raise it.error(f"M98 repeat ran more than {it.max_loop_iterations} times")
            frame.source.seek(frame.start)
            return True
        self.frames.pop()
        it.params.leave_call({}, shared_locals=True)
        it.jump(*frame.return_to)
        return True

    def autorestore_here(self) -> None:
        """M73: the running subroutine restores the modal state when it returns."""
        if not self.frames:
            raise self.it.error("M73 may only be used inside a subroutine")
        self.frames[-1].autorestore = self.it.setup.save_modal()
