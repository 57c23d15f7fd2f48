"""Program files read line by line with byte offsets, so O-word loops and subroutines can jump
back (as LinuxCNC does) without holding the whole program in memory.

Lines are read ahead in blocks of about a megabyte; the fast path takes whole runs of plain lines
from the block (``raw_block`` / ``advance``), the full interpreter one line at a time (``readline``).
"""
from __future__ import annotations

import io
import itertools
import os

from ..errors import GCodeError
from ..inputs import why_not_regular

READ_AHEAD_BYTES = 1 << 20
# A longer line is refused (LinuxCNC refuses lines of more than 255 characters; real programs
# stay under 200): reading a file that is not a program (/dev/zero, a binary without newlines)
# must stop instead of growing one line without end.
MAX_LINE_BYTES = 1 << 16


class SourceFile:
    """One open program file; lines come out decoded, with their 1-based numbers."""

    def __init__(self, path, index: int):
        self.path = os.fspath(path)
        self.index = index       # position in Program.files
        try:
            # a named pipe, a device, a socket: never opened (opening a pipe blocks until a
            # writer comes, and the program is read more than once), refused as not a file
            what = why_not_regular(self.path)
            if what is not None and what != "a directory":
                raise GCodeError(f"Unable to open file: it is {what}, not a regular file (save "
                                 "the program to a file and give that)", file=self.path)
            self.handle = open(self.path, "rb")
        except IsADirectoryError:
            raise GCodeError("Unable to open file: it is a directory", file=self.path) from None
        except OSError as e:
            raise GCodeError(f"Unable to open file: {e.strerror}", file=self.path) from None
        self.size = os.fstat(self.handle.fileno()).st_size    # bytes (0 for a pipe)
        head = self.handle.read(4)
        if head in (b"\xff\xfe\x00\x00", b"\x00\x00\xfe\xff"):     # before UTF-16's: ff fe begins both
            self.handle.close()
            raise GCodeError("File is UTF-32 encoded: save the program as ASCII or UTF-8 text",
                             file=self.path, line=1)
        if head[:2] in (b"\xff\xfe", b"\xfe\xff"):
            self.handle.close()
            raise GCodeError("File is UTF-16 encoded: save the program as ASCII or UTF-8 text",
                             file=self.path, line=1)
        # the first line starts after a UTF-8 byte order mark
        self.start = 3 if head[:3] == b"\xef\xbb\xbf" else 0
        self.offset = self.start
        self.handle.seek(self.offset)
        self.lineno = 0
        self.buf: list[bytes] = []      # read-ahead raw lines
        self.at = 0                     # next unread index in buf
        self.buf_start = (self.offset, 0)   # (byte offset, lines before) of buf[0]
        self.buf_offsets: list[int] | None = None   # byte offset of each line of buf, on demand
        self.carry = b""                # bytes read after the last newline of the block
        self.refused: GCodeError | None = None    # a line too long, met reading ahead

    def tell(self) -> tuple[int, int]:
        """Where the next line starts: (byte offset, number of lines already read)."""
        return self.offset, self.lineno

    def seek(self, where: tuple[int, int]) -> None:
        offset, lineno = where
        k = lineno - self.buf_start[1]
        if 0 <= k < len(self.buf):
            # a loop jumping back into the lines read ahead: no re-reading of the file
            if self.buf_offsets is None:
                self.buf_offsets = list(itertools.accumulate(map(len, self.buf),
                                                             initial=self.buf_start[0]))
            if self.buf_offsets[k] == offset:
                self.offset, self.lineno, self.at = offset, lineno, k
                return
        self.offset, self.lineno = offset, lineno
        self.handle.seek(self.offset)
        self.buf, self.at, self.carry, self.refused = [], 0, b"", None
        self.buf_start, self.buf_offsets = (offset, lineno), None

    def rewind(self) -> None:
        """Back to the first line (a subroutine file searched for its sub)."""
        self.seek((self.start, 0))

    def _fill(self) -> bool:
        """Read-ahead lines available (reading the next block when the last one is used up)."""
        if self.at < len(self.buf):
            return True
        if self.refused is not None:
            raise self.refused
        self.buf, self.at = [], 0
        self.buf_start, self.buf_offsets = (self.offset, self.lineno), None
        while not self.buf:
            data = self.handle.read(READ_AHEAD_BYTES)
            if not data:                # end of file: a last line without its newline
                self.buf, self.carry = ([self.carry] if self.carry else []), b""
                break
            data = self.carry + data if self.carry else data
            cut = data.rfind(b"\n") + 1
            self.carry = data[cut:]
            if cut:
                self.buf = io.BytesIO(data[:cut]).readlines()
            if len(self.carry) > MAX_LINE_BYTES and not self.buf:
                self.refused = self._too_long(self.carry, self.lineno + 1)
                raise self.refused
        if self.buf and max(map(len, self.buf)) > MAX_LINE_BYTES:
            # the lines before the long one are read first, then the long one is refused
            k = next(i for i, raw in enumerate(self.buf) if len(raw) > MAX_LINE_BYTES)
            self.refused = self._too_long(self.buf[k], self.lineno + k + 1)
            del self.buf[k:]
            if not self.buf:
                raise self.refused
        return bool(self.buf)

    def _too_long(self, raw: bytes, lineno: int) -> GCodeError:
        if b"\x00" in raw:
            why = "Binary data (NUL byte) in file: this is not a G-code program"
        elif b"\r" in raw:
            why = (f"Line longer than {MAX_LINE_BYTES} bytes: the file's lines end with a "
                   "carriage return (CR) only; save it with LF or CR LF line ends")
        else:
            why = f"Line longer than {MAX_LINE_BYTES} bytes: this is not a G-code program"
        return GCodeError(why, file=self.path, line=lineno)

    def readline(self) -> str | None:
        if not self._fill():
            return None
        raw = self.buf[self.at]
        self.at += 1
        self.offset += len(raw)
        self.lineno += 1
        return self._decode(raw)

    def _decode(self, raw: bytes) -> str:
        if b"\x00" in raw:
            raise GCodeError("Binary data (NUL byte) in file: this is not a G-code program",
                             file=self.path, line=self.lineno)
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as e:
            raise GCodeError(f"Invalid UTF-8 byte 0x{raw[e.start]:02x}: the file is not "
                             "ASCII or UTF-8 text", file=self.path, line=self.lineno,
                             column=e.start + 1) from None
        return text.rstrip("\r\n")

    def raw_block(self, limit: int) -> list[bytes]:
        """Up to ``limit`` read-ahead raw lines not consumed yet (reading ahead if none are left).
        Bounded: the fast path asks before every line the full interpreter takes, and a copy of
        the whole read-ahead block each time made long programs of other lines quadratic."""
        if not self._fill():
            return []
        return self.buf[self.at:self.at + limit]

    def next_raw(self) -> bytes | None:
        """The next raw line if it is read ahead already (None: not without reading)."""
        return self.buf[self.at] if self.at < len(self.buf) else None

    def advance(self, n: int) -> None:
        """Consume n lines of the block (already handled by the caller)."""
        raws = self.buf[self.at:self.at + n]
        self.offset += sum(map(len, raws))
        self.lineno += n
        self.at += n

    def close(self) -> None:
        self.handle.close()
