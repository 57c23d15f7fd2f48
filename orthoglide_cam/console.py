"""The ``orthoglide-post`` console script: the process around ``cli.main``.

Kept out of ``cli`` because it must act before numpy is imported, and numpy comes with ``cli``.
"""
from __future__ import annotations

import errno
import os
import sys

BROKEN_PIPE_EXIT = 141      # 128 + SIGPIPE: what a shell reports for a tool its reader left (| head)


class OutputStreamError(BaseException):
    """Writing stdout or stderr failed (a full disk, a closed stream, a reader gone). A
    BaseException so that no ``except Exception`` of a stage takes it for a defect of its own."""

    def __init__(self, name: str, error: OSError):
        super().__init__(f"cannot write to {name}: {error.strerror or error}")
        self.name, self.error = name, error


class _Guarded:
    """sys.stdout or sys.stderr: a write or flush that fails raises ``OutputStreamError`` once;
    later writes are dropped (the run is ending, and nothing can be said there any more)."""

    def __init__(self, stream, name: str):
        self._stream, self._name, self._failed = stream, name, False

    def _call(self, what, *args):
        if self._failed:
            return 0
        try:
            return getattr(self._stream, what)(*args)
        except OSError as e:
            self._failed = True
            raise OutputStreamError(self._name, e) from None

    def write(self, text):
        return self._call("write", text)

    def flush(self):
        return self._call("flush")

    def __getattr__(self, name):        # encoding, errors, isatty, fileno, buffer...
        return getattr(self._stream, name)


class _Closed:
    """A standard stream that was closed when the command started: writing to it fails as on a
    closed descriptor (its descriptor holds /dev/null, so no file we open takes it)."""
    encoding, errors = "utf-8", "strict"

    def write(self, text):
        raise OSError(errno.EBADF, "Bad file descriptor (the stream is closed)")

    def flush(self):
        pass

    def isatty(self):
        return False


def _guard_std_streams() -> None:
    """Descriptors 0, 1 and 2 always open (a closed one holds /dev/null: a file opened later must
    not become our stdout, nor a worker's stderr), and stdout and stderr guarded."""
    for fd, name in ((0, "stdin"), (1, "stdout"), (2, "stderr")):
        try:
            os.fstat(fd)
        except OSError:
            null = os.open(os.devnull, os.O_RDWR)
            if null != fd:
                os.dup2(null, fd)
                os.close(null)
            if fd:
                setattr(sys, name, _Closed())
    sys.stdout = _Guarded(sys.stdout, "stdout")
    sys.stderr = _Guarded(sys.stderr, "stderr")


def _report_stream_error(e: OutputStreamError) -> int:
    """A reader gone (EPIPE): quiet, as a Unix tool ended by SIGPIPE; else one line, exit 2."""
    if e.error.errno == errno.EPIPE:
        return BROKEN_PIPE_EXIT
    if e.name == "stdout":
        try:
            print(f"error: {e}", file=sys.stderr)
        except OutputStreamError:
            pass
    return 2


def main():
    """Run the command line, then end the process without Python's teardown of numpy and the
    other extensions: about 20 ms that the OS does anyway, a tenth of a ``--canon`` run. Every
    output is complete by then (files by their ``with`` blocks, worker pools by theirs); stdout
    and stderr are flushed here."""
    # One BLAS thread unless the user says otherwise: our arrays are long and the matrices 3x3,
    # so BLAS threads only cost start-up and, beside our worker processes, oversubscribe the cores.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    # first thing: Ctrl-C and SIGTERM end every stage, start-up included, quietly with exit 130
    from .processes import (INTERRUPTED_EXIT, Interrupted, cleaning_up, install_interrupt_handlers,
                            interrupt_message, interrupted_by)
    install_interrupt_handlers()
    _guard_std_streams()
    try:
        from .cli import main as cli_main
        cli_main()
        code = 0
    except SystemExit as e:
        if e.code is None or isinstance(e.code, int):
            code = e.code or 0
        else:
            print(e.code, file=sys.stderr)
            code = 1
    except Interrupted as e:
        cleaning_up(e)
        print(interrupt_message(str(e)), file=sys.stderr)
        code = INTERRUPTED_EXIT
    except OutputStreamError as e:
        code = _report_stream_error(e)
    if interrupted_by() is not None and code != INTERRUPTED_EXIT:
        # its exception was lost (Python drops one raised in a finalizer); the commit refused
        print(interrupt_message(), file=sys.stderr)
        code = INTERRUPTED_EXIT
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except OutputStreamError as e:
            code = max(code, _report_stream_error(e))
        except ValueError:      # closed
            pass
    os._exit(code)
