"""Output files that appear whole or not at all, and a run's outputs committed together.

Every file is written under a temporary name of our own beside its target (``.NAME.ogpPID-XXXXXXXX.part``,
NAME cut so the whole stays within the file system's name limit) and renamed onto the target
(os.replace: atomic on POSIX within one folder). ``OutputSet`` holds a whole run's files (setpoints,
JSON, HTML, STL) under their temporary names until every stage has succeeded, then renames them
together; an error or an interrupt removes them and leaves every previous output as it was. A
temporary file whose writer is no longer alive (a run killed by SIGKILL) is removed by the next run
that writes in that folder.

An output that is (or links to) a character device or a FIFO (``/dev/null``, ``/dev/stdout``, a
pipe to ``halstreamer``) is never renamed over: it is staged in the temporary folder (``$TMPDIR``)
and written into the device as a stream at the commit, before the renames. A block device or a
socket is refused. No output may be an input of the run (``OutputSet.protect``) or another output.
"""
from __future__ import annotations

import contextlib
import errno
import os
import re
import secrets
import signal
import stat
import tempfile
from pathlib import Path

from ..errors import OrthoglideError

# .NAME.ogpPID-TOKEN.part[.SUFFIX]: the PID says whether its writer may still be running
TEMP_RE = re.compile(r"^\..*\.ogp(?P<pid>\d+)-[0-9a-z]{8}\.part(\.[0-9A-Za-z]{1,8})?$")
_NAME_BYTES = 96          # of the target's name kept in the temporary one (255 is the usual limit)
_SIGNALS = {signal.SIGINT, signal.SIGTERM}


def _target(path) -> Path:
    """Where the bytes go: through a symlink to its target (renaming onto the link would replace
    the link by a plain file and leave its target stale)."""
    path = Path(path)
    return Path(os.path.realpath(path)) if path.is_symlink() else path


def stream_kind(path) -> str | None:
    """"character device" or "FIFO" when ``path`` is one or links to one (its output is written
    into it as a stream, never renamed over it); None otherwise (a regular file, nothing yet)."""
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        return None
    return "character device" if stat.S_ISCHR(mode) else "FIFO" if stat.S_ISFIFO(mode) else None


def _stream_into(tmp: Path, final: Path, written: list) -> None:
    """Copy the staged file ``tmp`` into the character device or FIFO ``final``, opened as it is
    (no creation, no truncation, no rename; a FIFO's open waits for its reader, interruptibly).
    ``written[0]`` counts the bytes that went in (an error or an interrupt may break off a stream)."""
    fd = os.open(final, os.O_WRONLY | os.O_NOCTTY)
    try:
        mode = os.fstat(fd).st_mode
        if not (stat.S_ISCHR(mode) or stat.S_ISFIFO(mode)):    # replaced since it was planned
            raise OSError(errno.EEXIST, "it is no longer a character device or FIFO")
        with open(tmp, "rb") as src:
            while chunk := src.read(1 << 20):
                view = memoryview(chunk)
                while view:
                    n = os.write(fd, view)
                    written[0] += n
                    view = view[n:]
    finally:
        os.close(fd)


@contextlib.contextmanager
def _through_stream(path: Path, suffix: str = ""):
    """A temporary path in the temporary folder, streamed into the device or FIFO ``path`` when
    the block completes (``atomic_write`` and ``atomic_path`` outside an ``OutputSet``)."""
    tmp = None
    try:
        with _signals_held():
            tmp = _create_temp(Path(tempfile.gettempdir()) / path.name, suffix)
        yield tmp
        _stream_into(tmp, path, [0])
    finally:
        if tmp is not None:
            _unlink_quietly(tmp)


def _umask_mode() -> int:
    """The mode a plainly created file gets (not 0600 like mkstemp's: users share setpoint files)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def _short(name: str, suffix: str = "") -> str:
    """A temporary name for target ``name``: the name cut at a character boundary, pid, token."""
    kept = name.encode()[:_NAME_BYTES].decode(errors="ignore")
    return f".{kept}.ogp{os.getpid()}-{secrets.token_hex(4)}.part{suffix}"


@contextlib.contextmanager
def _signals_held():
    """Ctrl-C and SIGTERM wait (they are delivered at the end) while a temporary file is created
    and registered for removal, so that no interrupt can come between the two."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _create_temp(path: Path, suffix: str = "") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    clear_stale(path.parent)
    while True:
        tmp = path.parent / _short(path.name, suffix)
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, _umask_mode())
        except FileExistsError:
            continue
        os.close(fd)
        return tmp


def _pid_alive(pid: int) -> bool:
    """Whether process ``pid`` may still write: it exists and is no zombie (a killed worker whose
    parent died too stays a zombie until init reaps it, and in a container init may never do)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:       # somebody else's process
        return True
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            state = f.read().rsplit(b")", 1)[1].split()[0]
        return state not in (b"Z", b"X")
    except (OSError, IndexError):  # no /proc (not Linux), or it went meanwhile
        return True


_cleared: set = set()


def clear_stale(folder, again: bool = False) -> list[Path]:
    """Remove our temporary files in ``folder`` whose writing process is gone (killed by SIGKILL,
    or its machine rebooted): they can be gigabytes, and nobody else will. Once per folder and
    process (``again``: once more, after this process stopped its workers). Returns what was
    removed."""
    folder = Path(folder)
    key = (os.getpid(), str(folder.resolve()))
    if key in _cleared and not again:
        return []
    _cleared.add(key)
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for e in entries:
        m = TEMP_RE.match(e.name)
        if m and not _pid_alive(int(m.group("pid"))) and e.is_file(follow_symlinks=False):
            with contextlib.suppress(OSError):
                os.unlink(e.path)
                removed.append(Path(e.path))
    return removed


@contextlib.contextmanager
def atomic_write(path, mode: str = "w", encoding: str | None = "utf-8", newline: str | None = None,
                 staged: bool = False):
    """``with atomic_write(p) as f: f.write(...)`` -- p appears only if the block completes.
    ``staged``: p is already a temporary file of an ``OutputSet`` (committed with the run's other
    outputs): it is written in place, not through a second temporary file."""
    binary = "b" in mode
    if staged:
        with open(path, mode, **({} if binary else {"encoding": encoding, "newline": newline})) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        return
    if stream_kind(path):            # a device or FIFO: written into, never renamed over
        with _through_stream(Path(path)) as tmp, \
                open(tmp, mode, **({} if binary else {"encoding": encoding, "newline": newline})) as f:
            yield f
        return
    path = _target(path)
    tmp = None
    try:
        with _signals_held():        # an interrupt comes once tmp is known, inside this try
            tmp = _create_temp(path)
        with open(tmp, mode, **({} if binary else {"encoding": encoding, "newline": newline})) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if tmp is not None:
            _unlink_quietly(tmp)
        raise


def _unlink_quietly(p):
    with contextlib.suppress(FileNotFoundError):
        os.unlink(p)


@contextlib.contextmanager
def atomic_path(path, staged: bool = False):
    """For writers that want a file name (numpy.savez, trimesh.export): yields a temporary path
    with the same suffix, renamed onto ``path`` only when the block completes. ``staged``: as for
    ``atomic_write``, ``path`` itself is yielded."""
    if staged:
        yield Path(path)
        return
    path = Path(path)
    suffix = path.suffix if re.fullmatch(r"\.[0-9A-Za-z]{1,8}", path.suffix) else ""
    if stream_kind(path):
        with _through_stream(path, suffix) as tmp:
            yield tmp
        return
    path = _target(path)
    tmp = None
    try:
        with _signals_held():
            tmp = _create_temp(path, suffix)
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        if tmp is not None:
            _unlink_quietly(tmp)
        raise


# ------------------------------------------------------------------------------- a run's outputs
def _reason(e: OSError) -> str:
    if e.errno == errno.ENAMETOOLONG:
        return "File name too long"
    return e.strerror or str(e)


def check_writable(path, what: str) -> None:
    """Raise ``OrthoglideError`` ('PATH: error: cannot write WHAT: REASON') when ``path`` certainly
    cannot be written: it is a folder, a parent is a file, its name is over the file system's
    limit, or the folder is not writable. Creates nothing; run before any work so a 10-minute
    simulation does not end in a write error that was known at start. A character device or FIFO
    is written into (it must be writable); a block device or a socket is refused."""
    path = Path(path)

    def fail(reason):
        raise OrthoglideError(f"cannot write {what}: {reason}", file=str(path))
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        mode = None
    if mode is not None and (stat.S_ISCHR(mode) or stat.S_ISFIFO(mode)):
        if not os.access(path, os.W_OK):
            fail(os.strerror(errno.EACCES))
        return
    if mode is not None and (stat.S_ISBLK(mode) or stat.S_ISSOCK(mode)):
        fail(f"it is a {'block device' if stat.S_ISBLK(mode) else 'socket'}: an output goes into a "
             "regular file, a character device or a FIFO")
    folder = path.parent
    try:
        while not folder.exists():
            if folder == folder.parent:
                break
            folder = folder.parent
        if not folder.is_dir():
            fail(f"{folder} is a file, not a folder")
        try:
            limit = os.pathconf(folder, "PC_NAME_MAX")
        except (OSError, ValueError):
            limit = 255
        for part in path.relative_to(folder).parts:
            if len(part.encode()) > limit:
                fail(f"File name too long ({len(part.encode())} bytes; the file system allows {limit})")
        if path.is_dir():
            fail("it is a folder")
        if os.statvfs(folder).f_flag & os.ST_RDONLY:
            fail(os.strerror(errno.EROFS))
        if not os.access(folder, os.W_OK | os.X_OK):
            fail(os.strerror(errno.EACCES))
    except OSError as e:
        fail(_reason(e))


INPUT = "an input of this run"


def overwrite_error(out, what: str, role: str, given: str, why: str = INPUT) -> OrthoglideError:
    """The refusal of an output ``out`` that resolves (symlinks followed) to an input ``given``."""
    name = "" if str(out) == str(given) else f" {given}"
    return OrthoglideError(f"cannot write {what}: it is {role}{name}, {why}: choose another name",
                           file=str(out))


def _staging_note(kind) -> str:
    return f" (staged in {tempfile.gettempdir()} to be streamed into the {kind})" if kind else ""


class OutputSet:
    """A run's output files, committed together. ``with outs.writing(final, what) as tmp:`` gives
    the writer a temporary path beside ``final`` (for a character device or FIFO, in the
    temporary folder); ``commit()`` streams the device outputs, then renames every file onto its
    target (and removes the files scheduled with ``remove``) once the run has succeeded;
    ``abort()`` removes the temporary files. Writing failures become ``OrthoglideError`` naming
    the target. No output may be an input (``protect``) or another output of the set.
    ``program``: whose outputs these are (the interrupt message names what was committed)."""

    def __init__(self, program=None):
        self.program = None if program is None else str(program)
        self.staged: list[tuple[Path, Path]] = []       # (temporary, final)
        self.streams: list[tuple[Path, Path]] = []      # (temporary, character device or FIFO)
        self.removals: list[Path] = []
        self._made_dirs: list[Path] = []
        self._what: dict[str, str] = {}                 # final -> what it is ("JSON report")
        self.inputs: dict[str, tuple] = {}               # real path -> (role, as given, why)

    def protect(self, path, role: str, why: str = INPUT) -> None:
        """``path`` is an input of the run (``role``: "the --machine file"): no output may resolve
        to it (symlinks followed), and no earlier output of that name is removed. ``why``: what
        makes it one (a file that does not exist yet but would be read as an input next time)."""
        if path is not None:
            self.inputs.setdefault(os.path.realpath(path), (role, str(path), why))

    def is_input(self, path) -> bool:
        return os.path.realpath(path) in self.inputs

    def _refuse_clash(self, final: Path, what: str) -> None:
        real = os.path.realpath(final)
        if real in self.inputs:
            raise overwrite_error(final, what, *self.inputs[real])
        for _, other in self.staged + self.streams:
            if os.path.realpath(other) == real:
                raise OrthoglideError(f"cannot write {what}: it is also this run's "
                                      f"{self._what.get(str(other), 'output')}", file=str(final))

    @contextlib.contextmanager
    def writing(self, final, what: str):
        kind = stream_kind(final)
        self._refuse_clash(Path(final), what)       # named as given, compared as resolved
        # through a symlink: the link stays, its target is replaced; a device or FIFO is written into
        final = Path(final) if kind else _target(final)
        check_writable(final, what)
        try:
            if kind:
                with _signals_held():
                    tmp = _create_temp(Path(tempfile.gettempdir()) / final.name)
                    self.streams.append((tmp, final))
            else:
                missing = [p for p in [final.parent, *final.parent.parents] if not p.exists()]
                with _signals_held():       # no interrupt between creating and registering
                    final.parent.mkdir(parents=True, exist_ok=True)
                    self._made_dirs += missing
                    tmp = _create_temp(final)
                    self.staged.append((tmp, final))
        except OSError as e:
            raise OrthoglideError(f"cannot write {what}: {_reason(e)}" + _staging_note(kind),
                                  file=str(final)) from None
        self._what[str(final)] = what
        try:
            yield tmp
        except OSError as e:
            self._unlink(tmp)             # a full disk: give the space back at once
            raise OrthoglideError(f"cannot write {what}: {_reason(e)}" + _staging_note(kind),
                                  file=str(final)) from None

    def remove(self, path) -> None:
        """At commit, remove ``path`` (an earlier run's file that must not be taken for this one's;
        never an input of the run)."""
        if not self.is_input(path):
            self.removals.append(Path(path))

    def commit(self) -> None:
        from ..processes import note_committed, raise_if_interrupted
        raise_if_interrupted()          # an interrupt whose exception Python dropped: no commit
        # the streams first, interruptibly (a FIFO's open waits for its reader): an error or an
        # interrupt there leaves every file as it was (the caller aborts the rest)
        while self.streams:
            tmp, final = self.streams[0]
            written, whole = [0], False
            try:
                _stream_into(tmp, final, written)
                whole = True
            except OSError as e:
                raise OrthoglideError(f"cannot write {self._what.get(str(final), 'output')}: {_reason(e)}",
                                      file=str(final)) from None
            finally:
                if whole or written[0]:
                    note_committed(self.program, "written" if whole else "partly written", [final])
            self._unlink(tmp)
            self.streams.pop(0)
        # the renames are not interrupted halfway by Ctrl-C or SIGTERM (delivered right after)
        old = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
        try:
            raise_if_interrupted()
        except BaseException:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
            raise
        done: list[Path] = []
        try:
            for tmp, final in self.staged:
                try:
                    os.replace(tmp, final)
                except OSError as e:
                    raise OrthoglideError(f"cannot write: {_reason(e)}", file=str(final)) from None
                done.append(final)
            self.staged = []
            removed = []
            for p in self.removals:
                try:
                    os.unlink(p)
                    removed.append(p)
                except FileNotFoundError:
                    pass
                except OSError as e:
                    raise OrthoglideError(f"cannot remove it (an earlier run's, not this run's output): "
                                          f"{_reason(e)}", file=str(p)) from None
            self.removals = []
            note_committed(self.program, "removed", removed)
        finally:
            note_committed(self.program, "written", done)
            signal.pthread_sigmask(signal.SIG_SETMASK, old)

    def abort(self) -> None:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
        try:
            for tmp, _ in self.staged + self.streams:
                self._unlink(tmp)
            self.staged, self.streams, self.removals = [], [], []
            for d in reversed(self._made_dirs):       # folders this run made for its outputs
                with contextlib.suppress(OSError):
                    d.rmdir()
            self._made_dirs = []
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)

    @staticmethod
    def _unlink(p):
        with contextlib.suppress(FileNotFoundError):
            os.unlink(p)
