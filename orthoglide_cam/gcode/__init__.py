"""RS274/NGC (LinuxCNC dialect) interpreter: a program file in, canonical motions out.

``interpret(path)`` returns a whole :class:`canon.Program`; ``iter_chunks(path)`` streams the
same motions as MOTION_DTYPE arrays so memory does not grow with program length.
"""
from __future__ import annotations

from .interpreter import MAX_LINES, Interpreter, program_from_chunks

__all__ = ["interpret", "iter_chunks", "Interpreter", "MAX_LINES"]


def iter_chunks(source, *, tool_table=None, search_path=(), warn_codes=(),
                max_loop_iterations=1_000_000, max_lines=MAX_LINES, chunk_size=65536,
                controller_table=None, rotary_axes=""):
    """Yield the program's motions and events as MOTION_DTYPE arrays, in order."""
    interp = Interpreter(source, tool_table=tool_table, search_path=search_path,
                         warn_codes=warn_codes, max_loop_iterations=max_loop_iterations,
                         max_lines=max_lines, chunk_size=chunk_size,
                         controller_table=controller_table, rotary_axes=rotary_axes)
    yield from interp.chunks()


def interpret(source, *, tool_table=None, search_path=(), warn_codes=(),
              max_loop_iterations=1_000_000, max_lines=MAX_LINES, chunk_size=65536,
              controller_table=None, progress=None, rotary_axes=""):
    """Interpret the program file ``source``; errors are GCodeError naming that file and line.

    ``tool_table``: tool number -> object with ``z_offset_mm`` and ``diameter_mm``;
    ``controller_table``: whether it is the controller's (.tbl; default: whether one is given),
    whose missing tools G43 refuses; else G43 takes 0 mm for them with a warning.
    ``search_path``: folders searched for ``NAME.ngc`` when ``o<NAME> call`` is not defined in
    the program (the program's own folder is always searched last).
    ``warn_codes``: codes such as ``"G12"`` or ``"M100"`` that are ignored with a warning
    instead of being an error.
    ``max_loop_iterations``: a loop jumping back more often than this is an error (runaway).
    ``max_lines``: executing more lines than this (each run of a loop or a call counted, lines
    skipped over included) is an error: it bounds the work of any program.
    ``rotary_axes``: the machine's rotary axes (``"ac"`` on an AC table, from its kinematics'
    ``coordinate_names``): their A/B/C words move them, as LinuxCNC runs them; any other
    A/B/C/U/V/W word that moves is an error naming the axis, a zero one is dropped with a warning.
    ``progress(done, total)``: called after each chunk with the bytes of the main file read so
    far (the furthest point: loops jump back) and its size.
    """
    interp = Interpreter(source, tool_table=tool_table, search_path=search_path,
                         warn_codes=warn_codes, max_loop_iterations=max_loop_iterations,
                         max_lines=max_lines, chunk_size=chunk_size,
                         controller_table=controller_table, rotary_axes=rotary_axes)
    chunks = interp.chunks()
    if progress is not None:
        chunks = _reporting(interp, chunks, progress)
    return program_from_chunks(interp, chunks)


def _reporting(interp: Interpreter, chunks, progress):
    furthest = 0
    for c in chunks:
        yield c
        main = interp.main_source
        if main is not None and main.size:
            furthest = max(furthest, min(main.offset, main.size))
            progress(furthest, main.size)
