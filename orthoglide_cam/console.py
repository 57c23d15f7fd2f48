"""The ``orthoglide-post`` console script: the process around ``cli.main``.

Kept out of ``cli`` because it must act before numpy is imported, and numpy comes with ``cli``.
"""
from __future__ import annotations

import os
import sys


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
    if interrupted_by() is not None and code != INTERRUPTED_EXIT:
        # its exception was lost (Python drops one raised in a finalizer); the commit refused
        print(interrupt_message(), file=sys.stderr)
        code = INTERRUPTED_EXIT
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (BrokenPipeError, ValueError):   # the reader went away (| head), or closed
            code = code or 1
    os._exit(code)
