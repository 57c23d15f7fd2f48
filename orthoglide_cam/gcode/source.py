"""Program files read line by line with byte offsets, so O-word loops and subroutines can jump
back (as LinuxCNC does) without holding the whole program in memory."""
from __future__ import annotations

import os

from ..errors import GCodeError


class SourceFile:
    """One open program file; lines come out decoded, with their 1-based numbers."""

    def __init__(self, path, index: int):
        self.path = os.fspath(path)
        self.index = index       # position in Program.files
        try:
            self.handle = open(self.path, "rb")
        except IsADirectoryError:
            raise GCodeError("Unable to open file: it is a directory", file=self.path) from None
        except OSError as e:
            raise GCodeError(f"Unable to open file: {e.strerror}", file=self.path) from None
        head = self.handle.read(4)
        self.handle.seek(0)
        if head[:2] in (b"\xff\xfe", b"\xfe\xff"):
            raise GCodeError("File is UTF-16 encoded: save the program as ASCII or UTF-8 text",
                             file=self.path, line=1)
        self.offset = 3 if head[:3] == b"\xef\xbb\xbf" else 0   # skip a UTF-8 byte order mark
        self.handle.seek(self.offset)
        self.lineno = 0

    def tell(self) -> tuple[int, int]:
        """Where the next line starts: (byte offset, number of lines already read)."""
        return self.offset, self.lineno

    def seek(self, where: tuple[int, int]) -> None:
        self.offset, self.lineno = where
        self.handle.seek(self.offset)

    def readline(self) -> str | None:
        raw = self.handle.readline()
        if not raw:
            return None
        self.offset += len(raw)
        self.lineno += 1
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

    def close(self) -> None:
        self.handle.close()
