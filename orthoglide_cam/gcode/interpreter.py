"""The RS274/NGC interpreter: LinuxCNC's dialect, executed line by line into canonical motions.

:class:`Interpreter` runs one program: it reads lines from the program file (``source``), hands
runs of plain motion lines to the fast path (``fastpath``) and every other line to the reader
(``read``: words, expressions) and then to the O-word flow (``oword``) or to the line's execution
(``convert``, with ``arc`` and ``cycles``). All of them read and write one machine state
(``state.Setup``) and the parameters (``parameters``); records go to ``output``.
"""
from __future__ import annotations

import os

import numpy as np

from .. import canon
from ..errors import GCodeError
from .comp import Compensation
from .convert import execute_block
from .oword import OWords
from .output import Records
from .parameters import Params
from .read import LineReader
from .source import SourceFile
from .spline import Splines
from .state import ROTARY, Setup

# Lines executed (each time a loop or a call runs them, skipped ones included) before the run
# is refused: a program that loops without end, or multiplies its lines by nested calls and
# loops, stops here. 10x the 1M-line jobs the tool is measured on; ``max_lines`` raises it.
MAX_LINES = 10_000_000


class Interpreter:
    """Runs one program; ``chunks()`` yields MOTION_DTYPE arrays as the program executes."""

    def __init__(self, source, *, tool_table=None, search_path=(), warn_codes=(),
                 max_loop_iterations=1_000_000, max_lines=MAX_LINES, chunk_size=65536,
                 fast_path=True, fast_min_run=16, controller_table=None, rotary_axes=""):
        self.path = os.fspath(source)
        # ``tool_table`` is the controller's (a LinuxCNC .tbl): a G43 of a tool missing from it
        # is LinuxCNC's error. Otherwise (default: when no table is given) nobody stated the
        # offsets: G43/G43.2 take the entry's (0 mm) or 0 mm, with a TOOL_OFFSET_ASSUMED warning
        self.controller_table = tool_table is not None if controller_table is None else bool(controller_table)
        self.files: list[str] = []
        self.messages: list[canon.Message] = []
        self.warnings: list[canon.Warning_] = []
        self._warned_once: set = set()
        self.lines_read = 0
        self.search_path = [os.fspath(p) for p in search_path]
        self.search_path.append(os.path.dirname(os.path.abspath(self.path)))
        self.warn_codes = {self._normalise_code(c) for c in warn_codes}
        self.max_loop_iterations = int(max_loop_iterations)
        self.max_lines = int(max_lines)
        self.fast_path = fast_path
        self.fast_min_run = fast_min_run     # shortest run of plain lines worth numpy
        self.setup = Setup()
        # the machine's rotary axes ("ac" on an AC table): their A/B/C words are axis words
        rotary = "".join(a for a in ROTARY if a in str(rotary_axes).lower())
        if len(rotary) != len(str(rotary_axes)):
            raise ValueError(f"rotary_axes takes letters of {ROTARY!r}, got {rotary_axes!r}")
        self.setup.rotary = rotary
        for number, t in (tool_table or {}).items():
            # [z offset, diameter, x offset, y offset], mm
            self.setup.tools[int(number)] = [float(getattr(t, "z_offset_mm", 0.0) or 0.0),
                                             float(getattr(t, "diameter_mm", 0.0) or 0.0),
                                             float(getattr(t, "x_offset_mm", 0.0) or 0.0),
                                             float(getattr(t, "y_offset_mm", 0.0) or 0.0)]
        self.params = Params(self.setup, self.error)
        self.owords = OWords(self)
        self.out = Records(self.setup, chunk_size, self.error)
        self.comp = Compensation(self)
        self.splines = Splines(self)
        self._open_files: dict[str, SourceFile] = {}
        self.source: SourceFile | None = None      # the file lines are read from now
        self.main_source: SourceFile | None = None  # the program file itself
        self.line_start = (0, 0)                   # where the line being executed starts
        self.reader: LineReader | None = None
        self.any_text = False       # a line that is not blank (comments count)
        self.any_code = False       # a line with more than comments

    @staticmethod
    def _normalise_code(code: str) -> str:
        c = str(code).strip().upper().replace(" ", "")
        if len(c) < 2 or c[0] not in "GM":
            raise ValueError(f"warn_codes entries look like 'G12' or 'M100', not {code!r}")
        v = float(c[1:])
        return f"{c[0]}{v:g}"

    # -- messages -------------------------------------------------------------------------------
    def error(self, message, column=None):
        s = self.setup
        return GCodeError(message, file=self.files[s.file_index] if self.files else self.path,
                          line=s.line_no or None, column=column)

    def warn(self, text, code="GCODE_WARNING"):
        self.warnings.append(canon.Warning_(self.setup.file_index, self.setup.line_no, text, code))

    def warn_once(self, key, text, code="GCODE_WARNING"):
        if key not in self._warned_once:
            self._warned_once.add(key)
            self.warn(text, code)

    # -- running ---------------------------------------------------------------------------------
    def chunks(self):
        """Execute the program, yielding motion arrays of at most ``chunk_size`` records. On a
        G-code error, the records before it are yielded, then the error is raised."""
        s = self.setup
        out = self.out
        main = self.open(self.path)
        self.source = self.main_source = main
        self.reader = LineReader(self.params, main.path)
        fast = None
        if self.fast_path:
            from .fastpath import FastPath
            fast = FastPath(s, out, self.execute_text, self.fast_min_run)
        percent_mode = False
        first_line = True
        try:
            while not s.ended:
                if fast is not None and self.any_code:
                    # never past the lines bound, so both paths stop at the same line
                    n = fast.bulk(self.source, self.max_lines - self.lines_read)
                    if n:
                        self.count_lines(n)
                        if len(out) >= out.chunk_size:
                            yield from out.drain(final=False)
                        continue
                self.line_start = self.source.tell()
                text = self.source.readline()
                if text is None:
                    if self.owords.frames:
                        raise self.error("File ended inside subroutine "
                                         f"o<{self.owords.frames[-1].name}>")
                    if self.source is not main:
                        raise self.error("File ended unexpectedly")
                    self._check_not_empty()
                    self.comp.program_end()
                    if percent_mode:
                        self.warn("File ended with no closing percent sign (warning only)")
                    else:
                        self.warn("File ended with no percent sign or program end (M2/M30); "
                                  "LinuxCNC would refuse this program (warning only)")
                    s.ended = True
                    break
                s.line_no = self.source.lineno
                s.file_index = self.source.index
                self.lines_read += 1
                if self.lines_read > self.max_lines:
                    self.count_lines(0)         # raises
                stripped = text.strip()
                if first_line and self.source is main:
                    if not stripped:
                        continue
                    first_line = False
                    if stripped.startswith("%"):
                        percent_mode = True
                        self.warn("Program is delimited by '%' lines (accepted)")
                        continue
                elif stripped[:1] == "%" and self.source is main and not self.owords.frames:
                    if not percent_mode:
                        if not self._only_blank_lines_follow():
                            raise self.error("Percent sign '%' found in the middle of the "
                                             "program")
                        # several posts end every file with a lone '%' and never open one
                        self.warn("Program ends with a '%' line but does not start with one "
                                  "(accepted: the program ends there)")
                    self._check_not_empty()
                    self.comp.program_end()
                    s.ended = True
                    break
                self.any_text = self.any_text or bool(stripped)
                self.execute_text(text)
                if len(out) >= out.chunk_size:
                    yield from out.drain(final=False)
        except GCodeError:
            # what ran before the error comes out first, as rs274 prints it, then the error;
            # a move the compensation still held never comes out (LinuxCNC's neither)
            out.discard_held()
            yield from out.drain(final=True)
            raise
        finally:
            for f in self._open_files.values():
                f.close()
        yield from out.drain(final=True)

    def count_lines(self, n: int) -> None:
        """``n`` more lines executed (or skipped); refused beyond ``max_lines``."""
        self.lines_read += n
        if self.lines_read > self.max_lines:
            raise self.error(f"Program ran more than {self.max_lines} lines (runaway loop? "
                             "see --max-lines)")

    def _check_not_empty(self) -> None:
        """A file with nothing to execute is not a program: most likely the wrong file or a
        failed export (rs274 refuses both a blank and a comments-only file too)."""
        if not self.any_code:
            self.setup.line_no = 1
            raise self.error("Empty program: the file holds no G-code" +
                             (" (only comments)" if self.any_text else ""))

    def _only_blank_lines_follow(self) -> bool:
        """Whether the rest of the file is blank (what follows a closing '%' is never run)."""
        try:
            while (text := self.source.readline()) is not None:
                if text.strip():
                    return False
        except GCodeError:      # not text at all: not a blank end of file
            return False
        return True

    def execute_text(self, text: str):
        """Read and execute one line (the line number is already in ``setup.line_no``)."""
        line = self.reader.read(text, self.setup.line_no)
        if not self.any_code:
            self.any_code = bool(line.words or line.gcodes or line.mcodes or line.assignments
                                 or line.oword is not None)
        if line.block_delete:
            return
        if line.comments:
            self._messages(line)
        if line.assignments:
            self.params.assign(line.assignments)
        if line.oword is not None:
            self.owords.execute(line)
        else:
            execute_block(self, line)

    def _messages(self, line):
        s = self.setup
        for body in line.comments:
            low = body.lstrip().lower()
            if low.startswith("abort,"):
                raise self.error(self.params.substitute(body.lstrip()[6:], self.reader))
            for kind in ("msg", "debug", "print"):
                if low.startswith(kind + ","):
                    txt = body.lstrip()[len(kind) + 1:]
                    if kind != "msg":
                        txt = self.params.substitute(txt, self.reader)
                    self.messages.append(canon.Message(s.file_index, s.line_no, kind.upper(),
                                                       txt))
                    break

    # -- what the steps call back ---------------------------------------------------------------
    def open(self, path) -> SourceFile:
        """The program file or a subroutine file, opened once per run."""
        path = os.fspath(path)
        key = os.path.abspath(path)
        if key in self._open_files:
            return self._open_files[key]
        src = SourceFile(path, len(self.files))
        self.files.append(path)
        self._open_files[key] = src
        return src

    def jump(self, src: SourceFile, where) -> None:
        """Continue reading ``src`` at ``where`` (a call, a return)."""
        self.source = src
        src.seek(where)
        self.reader.filename = src.path

    def end_program(self) -> None:
        """M2, M30 (and M99 in the main program): LinuxCNC's reset, the END record, stop."""
        self.comp.program_end()
        self.setup.end_of_program_reset()
        self.out.event(canon.END)
        self.setup.ended = True

    def restore_modal(self, saved: dict) -> None:
        if self.setup.restore_modal(saved):
            self.out.event(canon.SPINDLE)


def program_from_chunks(interp: Interpreter, chunks) -> canon.Program:
    arrays = list(chunks)
    motions = np.concatenate(arrays) if arrays else canon.empty(0)
    return canon.Program(motions=motions, files=list(interp.files), messages=interp.messages,
                         warnings=interp.warnings, lines_read=interp.lines_read)
