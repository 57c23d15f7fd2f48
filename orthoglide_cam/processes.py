"""Interrupts and child processes: Ctrl-C and SIGTERM end a run the same quiet way (exit 130, its
temporary files removed), and no worker process outlives the process that started it.

Kept free of numpy so the console script can install the handlers first thing.
"""
from __future__ import annotations

import os
import signal
import sys

INTERRUPTED_EXIT = 130      # the shell's code for a run ended by Ctrl-C; SIGTERM gets the same


def _status_mb(field: str) -> float | None:
    """A memory line of /proc/self/status (VmHWM, VmRSS), MB; None where there is none."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return None


def peak_rss_mb() -> float:
    """This process's own peak resident set so far, MB (VmHWM: ``ru_maxrss`` would carry the
    parent's from the fork before exec)."""
    hwm = _status_mb("VmHWM")
    if hwm is not None:
        return hwm
    import resource
    return float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) / 1024.0


_FORKED_PEAK = {"mb": 0.0}    # the largest peak of a forked worker since the last reset


def forked_peak_mb(reset: bool = False) -> float:
    """The largest peak resident set (VmHWM) of this process's forked workers (``forked_map``)
    since the last reset, MB. It counts the pages a worker shares with this process (those
    resident at the fork are in its resident set from the start), so each worker adds at most
    this much to the job's memory; what it adds at least is not measurable from its counters (a
    page it copies on writing replaces a shared one in its resident set)."""
    out = _FORKED_PEAK["mb"]
    if reset:
        _FORKED_PEAK["mb"] = 0.0
    return out


class Interrupted(BaseException):
    """Raised in the main thread by SIGINT or SIGTERM. Not a KeyboardInterrupt: click turns that
    into 'Aborted!' and exit 1. A BaseException so that no ``except Exception`` swallows it."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    def __reduce__(self):          # crosses a process pool's result pipe
        return Interrupted, (self.signum,)


# signal: the first interrupt's number; cleanup: our code has caught that interrupt and is
# cleaning up (later signals must not break it off); in_job: a pool worker runs a job
_state = {"signal": None, "cleanup": False, "in_job": True}


def _handler(signum, frame):
    if _state["signal"] is None:
        _state["signal"] = signum
    if _state["cleanup"]:
        # a second Ctrl-C, or the SIGTERM a parent sends after the terminal's SIGINT: the
        # cleanup the first one started goes on
        return
    if not _state["in_job"]:          # an idle pool worker: nothing of ours to clean up
        os._exit(INTERRUPTED_EXIT)
    # Raised again at every signal until our code has caught one (``cleaning_up``): the handler
    # runs wherever the main thread is, and the exception can be lost there, in a finalizer or
    # in a library's ``except BaseException`` (trimesh guards its optional imports so).
    raise Interrupted(_state["signal"])


def cleaning_up(exc: BaseException | None = None) -> bool:
    """Called where our code catches an exception and cleans up: if it is the interrupt, later
    signals wait until the cleanup is done. Returns whether ``exc`` is an interrupt."""
    if isinstance(exc, Interrupted):
        _state["cleanup"] = True
        return True
    return False


def raise_if_interrupted() -> None:
    """Raise ``Interrupted`` if a signal came, also one whose exception was lost: a handler that
    runs inside a finalizer or a callback has its exception printed and dropped by Python."""
    if _state["signal"] is not None:
        raise Interrupted(_state["signal"])


def interrupted_by() -> int | None:
    return _state["signal"]


def _deliver_later(signum: int) -> None:
    import _thread
    import time
    time.sleep(0.01)
    _thread.interrupt_main(signum)


def _unraisable(info) -> None:
    """Python drops an exception raised in a finalizer or a callback, and prints it: an interrupt
    landing there is delivered again to the main thread, quietly."""
    if isinstance(info.exc_value, Interrupted):
        if not _state["cleanup"]:
            # from another thread, a moment later: the main thread runs the handler once it is
            # back in the code it was running (raised in the hook, it would be dropped again; if
            # it lands in a finalizer again, this repeats)
            import _thread
            _thread.start_new_thread(_deliver_later, (info.exc_value.signum,))
        return
    sys.__unraisablehook__(info)


def install_interrupt_handlers() -> None:
    """SIGINT and SIGTERM raise ``Interrupted`` in the main thread."""
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, _handler)
    sys.unraisablehook = _unraisable


def die_with_parent(parent_pid: int | None = None) -> None:
    """Ask Linux to SIGKILL this process when its parent dies (prctl PR_SET_PDEATHSIG), so that a
    worker never outlives a command killed by SIGKILL; elsewhere nothing. If the parent is already
    gone (it died before the request), exit now."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes
            libc = ctypes.CDLL(None, use_errno=True)
            PR_SET_PDEATHSIG = 1
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if parent_pid is not None and os.getppid() != parent_pid:
        os._exit(INTERRUPTED_EXIT)


def pool_worker_init(parent_pid: int) -> None:
    """Initializer of the command's worker processes (several programs): they die with the command,
    and an interrupt ends the job they run the same way as in the command itself (temporary files
    removed), or the idle worker at once."""
    die_with_parent(parent_pid)
    _state.update(signal=None, cleanup=False, in_job=False)
    install_interrupt_handlers()


_FORKED_TASK = None


def _forked_init(initializer):
    import signal
    die_with_parent()
    # the parent decides on an interrupt (it stops the pool); the command's handlers, inherited
    # through the fork, would unwind a job that is not running here
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if initializer is not None:
        initializer()


def _forked_task(item):
    fn, ctx = _FORKED_TASK
    return fn(ctx, item), _status_mb("VmHWM") or 0.0


def forked_map(fn, ctx, items, workers: int, initializer=None, here_first: bool = False):
    """fn(ctx, item) for the items, in order: here, or in ``workers`` forked processes that
    inherit ctx (a plan, a path: nothing large is pickled, only the results), which die with this
    one and leave interrupts to it (leaving the loop early stops them). ``initializer()`` runs in
    each worker first. The results are those of the loop here: work that divides. The workers'
    largest peak memory is kept (``forked_peak_mb``). ``here_first``: the first item runs here
    while the workers run the others (this process is one of the batch's, and the workers are
    forked before it starts)."""
    import multiprocessing as mp
    items = list(items)
    if workers <= 1 or len(items) < 2 or "fork" not in mp.get_all_start_methods():
        for item in items:
            yield fn(ctx, item)
        return
    global _FORKED_TASK
    outer, _FORKED_TASK = _FORKED_TASK, (fn, ctx)
    here = items[:1] if here_first else []
    rest = items[len(here):]
    try:
        with mp.get_context("fork").Pool(min(workers, len(rest)), initializer=_forked_init,
                                         initargs=(initializer,)) as pool:
            forked = pool.imap(_forked_task, rest, chunksize=1)     # dispatched now, in the background
            for item in here:
                yield fn(ctx, item)
            for out, peak_mb in forked:
                _FORKED_PEAK["mb"] = max(_FORKED_PEAK["mb"], peak_mb)
                yield out
    finally:
        _FORKED_TASK = outer


def threaded_map(fn, ctx, items, workers: int):
    """fn(ctx, item) for the items, in order, in ``workers`` threads: for work whose compiled
    kernels release the GIL (no fork, nothing pickled). At most two results a thread wait to be
    taken; leaving the loop early cancels the rest."""
    items = list(items)
    if workers <= 1 or len(items) < 2:
        for item in items:
            yield fn(ctx, item)
        return
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor
    pool = ThreadPoolExecutor(workers)
    try:
        rest = iter(items)
        pending = deque(pool.submit(fn, ctx, item) for _, item in zip(range(2 * workers), rest))
        while pending:
            result = pending.popleft().result()
            for item in rest:
                pending.append(pool.submit(fn, ctx, item))
                break
            yield result
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


class job_running:
    """``with job_running():`` around a job in a pool worker: an interrupt now unwinds it."""

    def __enter__(self):
        _state["in_job"] = True
        if _state["signal"] is not None:      # arrived between jobs
            raise Interrupted(_state["signal"])

    def __exit__(self, exc_type, exc, tb):
        _state["in_job"] = False
        if cleaning_up(exc):
            os._exit(INTERRUPTED_EXIT)     # the job has cleaned up; the command does the rest
        return False


def stop_children(children, timeout_s: float = 30.0, resend_s: float = 0.5) -> None:
    """Interrupt these worker processes (SIGTERM: their handler unwinds the job and removes its
    temporary files) and wait for them; SIGKILL those still running after ``timeout_s``. The
    SIGTERM is sent again every ``resend_s`` until a worker ends: its first interrupt may have
    been lost in a library's code, and one that is cleaning up ignores the repeats."""
    import time
    children = list(children)
    deadline = time.monotonic() + timeout_s
    while children and time.monotonic() < deadline:
        for c in children:
            try:
                os.kill(c.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        wait_until = min(deadline, time.monotonic() + resend_s)
        for c in children:
            c.join(max(0.0, wait_until - time.monotonic()))
        children = [c for c in children if c.is_alive()]
    for c in children:
        c.kill()
        c.join(5)


# What this process has committed (renamed onto their names, streamed, removed), per program: the
# interrupt message says exactly that (``interrupt_message``), whatever stage the signal strikes.
_committed: dict[str, dict[str, list[str]]] = {}
_programs: list[str] = []


def note_programs(programs) -> None:
    """The programs of the run, in order (the interrupt message names those with nothing written)."""
    _programs[:] = [str(p) for p in programs]


def note_committed(program: str | None, how: str, paths) -> None:
    """``how``: "written", "partly written" (a stream the interrupt or an error broke off) or
    "removed" (an earlier run's file)."""
    if paths:
        _committed.setdefault(str(program or ""), {}).setdefault(how, []).extend(map(str, paths))


def interrupt_message(signame: str | None = None) -> str:
    """One line: what was committed before the interrupt, per program, and which programs got
    nothing; "no output written" when nothing was."""
    head = f"interrupted ({signame})" if signame else "interrupted"
    if not any(_committed.values()):
        return head + ": no output written"
    parts = []
    for prog, done in _committed.items():
        words = "; ".join(f"{how} {', '.join(paths)}" for how, paths in done.items())
        parts.append(f"{prog}: {words}" if prog else words)
    nothing = [p for p in _programs if p not in _committed]
    return (head + ": committed before it: " + "; ".join(parts)
            + (f"; nothing written for {', '.join(nothing)}" if nothing else ""))
