"""Input files read bounded: a file the job needs is a regular file (a named pipe would block, a
device never ends), checked with ``os.stat`` before it is opened, opened once, and read up to a
byte limit per kind of input (``MAX_BYTES``); beyond it the file is refused, naming the limit.

The program itself is never read whole: the interpreter streams it (a line at most
``gcode.source.MAX_LINE_BYTES``) and the tool-comment scan reads it in blocks
(``BLOCK_BYTES``). Kept free of numpy (the machine file is read at start-up).
"""
from __future__ import annotations

import os
import stat

from .errors import OrthoglideError

MB = 10 ** 6
# the largest file read of each kind (bytes): far above any real one (a machine file or tool table
# is a few kB, a CAMotics project tens of kB, a binary STL 50 bytes a triangle: 512 MB are 10
# million triangles, beyond what the exact booleans take in reasonable time)
MAX_BYTES = {
    "machine file": 4 * MB,
    "tool table": 4 * MB,
    "CAMotics project": 16 * MB,
    "mesh": 512 * MB,
}
BLOCK_BYTES = 1 << 24          # the program's tool-comment scan reads it in blocks of this size

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a named pipe (FIFO)"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"))


def not_regular(mode: int) -> str | None:
    """What a file of this ``st_mode`` is when it is not a regular file ("a named pipe (FIFO)",
    ...), else None."""
    if stat.S_ISREG(mode):
        return None
    return next((what for test, what in _KINDS if test(mode)), "not a regular file")


def why_not_regular(path) -> str | None:
    """None for a regular file (or a link to one), else what it is; OSError when it cannot be
    stat'ed (missing, no permission)."""
    return not_regular(os.stat(path).st_mode)


def is_regular(path) -> bool:
    try:
        return why_not_regular(path) is None
    except (OSError, ValueError):
        return False


def _size(n: int) -> str:
    return f"{n / 1e9:.3g} GB" if n >= 1e9 else f"{n / 1e6:.3g} MB" if n >= 1e6 else f"{n:,} bytes"


def read_bytes(path, what: str, kind: str | None = None, error=OrthoglideError) -> bytes:
    """The whole of the input file ``path`` (``what`` names it in messages: "machine file"), at
    most ``MAX_BYTES[kind]`` bytes (``kind`` default ``what``). A file that is not a regular one
    or is larger is refused with ``error``; a missing or unreadable one raises the OSError."""
    limit = MAX_BYTES[kind or what]
    path = os.fspath(path)
    st = os.stat(path)
    if (is_what := not_regular(st.st_mode)) is not None:
        raise error(f"cannot read {what}: it is {is_what}, not a regular file", file=path)
    if st.st_size > limit:
        raise error(f"cannot read {what}: it is {_size(st.st_size)}, over the {_size(limit)} limit "
                    f"on a {kind or what}", file=path)
    # O_NONBLOCK: should the name have become a FIFO since the stat, opening it does not block
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    with os.fdopen(fd, "rb") as f:
        if (is_what := not_regular(os.fstat(fd).st_mode)) is not None:
            raise error(f"cannot read {what}: it is {is_what}, not a regular file", file=path)
        data = f.read(limit + 1)
    if len(data) > limit:           # it grew since the stat
        raise error(f"cannot read {what}: it is over the {_size(limit)} limit on a {kind or what}", file=path)
    return data


def check_file(path, what: str, kind: str | None = None, error=OrthoglideError) -> None:
    """``read_bytes``'s checks without the read, for files a library opens itself (trimesh)."""
    limit = MAX_BYTES[kind or what]
    st = os.stat(os.fspath(path))
    if (is_what := not_regular(st.st_mode)) is not None:
        raise error(f"cannot read {what}: it is {is_what}, not a regular file", file=os.fspath(path))
    if st.st_size > limit:
        raise error(f"cannot read {what}: it is {_size(st.st_size)}, over the {_size(limit)} limit "
                    f"on a {kind or what}", file=os.fspath(path))


def text_blocks(path, max_lines: int | None = None, max_line_bytes: int = 1 << 16):
    """A regular file's text in blocks of about ``BLOCK_BYTES``, each ending at a line end (the
    last one where the file ends), decoded as UTF-8 with errors replaced: its first ``max_lines``
    lines at most, and none from a line longer than ``max_line_bytes`` on (the interpreter refuses
    that line; ``gcode.source.MAX_LINE_BYTES``), so memory stays within two blocks whatever the
    file. Nothing for a file that is not regular or cannot be read."""
    if not is_regular(path):
        return
    try:
        f = open(path, "rb")
    except OSError:
        return
    with f:
        carry, lines = b"", 0
        while max_lines is None or lines < max_lines:
            data = f.read(BLOCK_BYTES)
            if not data:            # the end: a last line without its newline
                block, carry, stop = carry, b"", True
            else:
                data = carry + data
                cut = data.rfind(b"\n") + 1
                block, carry = data[:cut], data[cut:]
                stop = len(carry) > max_line_bytes
            if block and max_lines is not None:
                n = block.count(b"\n") + (not block.endswith(b"\n"))
                if lines + n > max_lines:
                    end = -1
                    for _ in range(max_lines - lines):
                        end = block.index(b"\n", end + 1)
                    block, n = block[:end + 1], max_lines - lines
                lines += n
            if block:
                yield block.decode("utf-8", errors="replace")
            if stop:
                return
