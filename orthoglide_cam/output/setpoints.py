"""Joint setpoint streams at the servo rate: CSV, LinuxCNC halstreamer text, NPZ.

Samples are t_k = k / rate from t = 0 until the first sample at or past the end of the plan (the
last one holds the final position). They are produced and written in chunks, so a 4-hour job at
1 kHz (15 million samples) never sits in memory, and through ``orthoglide_cam.output.atomic`` so a failed or
interrupted run leaves no file under the final name. Text is formatted by a vectorised fixed-point
printer (numpy's per-row ``savetxt`` manages about 0.3 million rows a second; this one about 4-5
million CSV rows alone, and the whole CSV export, positions included, 2.2 million samples a
second in ``bench/bench_plan.py``).
"""
from __future__ import annotations

import json
import math
import shutil
import sys
import tempfile
import zipfile
from fractions import Fraction
from pathlib import Path

import numpy as np

from ..path import frames
from ..processes import cores, forked_map, threaded_map
from .atomic import atomic_path, atomic_write

FORMATS = ("csv", "hal", "npz")
CHUNK_SAMPLES = 1 << 15    # a chunk's (N, 3) temporaries stay in the cache (bench: 1.2-1.3x 1 << 17)
RHO_DECIMALS = 6          # mm: 1 nm at least, far below any encoder
JERK_NOISE_SHARE = 1e-3   # printed rounding may add at most this share of the jerk limit
RATE_DECIMALS = 3         # mm/s and mm/s^2 of the extra columns
BLOCK_CHUNKS = 8          # chunks a block of the export holds (what a worker formats at once)
PARALLEL_EXPORT_SAMPLES = 1 << 20  # a jerk-limited stream of this many samples, in numpy, is
#   computed and formatted on every core (forked workers; the file the same bytes)
PARALLEL_THREADS_SAMPLES = 1 << 16  # the compiled kernels' stream of this many samples on every
#   core, in threads (starting them costs little)
EXPORT_COMPILED_MIN = 1 << 18  # samples from which a stream is computed and printed by the compiled
#   kernels (``timing.stream_kernels``, ``format_kernel``: the same bytes), or once numba is loaded



def joint_columns(machine) -> tuple[list[str], list[str]]:
    """The stream's joint columns and their units: rho1..rho3 (mm, the stream's names for the
    three translational joints on every kinematics), then the kinematics' further joints by
    ``joint_names`` / ``joint_units`` (a table's a, c in deg)."""
    k = machine.kinematics
    return (["rho1", "rho2", "rho3"] + list(k.joint_names[3:]),
            ["mm", "mm", "mm"] + list(k.joint_units[3:]))


def _unit_groups(names, units) -> str:
    """'rho1 rho2 rho3 (mm)', and ', a c (deg)' after it for further units."""
    out, i = [], 0
    while i < len(names):
        j = i
        while j < len(names) and units[j] == units[i]:
            j += 1
        out.append(" ".join(names[i:j]) + f" ({units[i]})")
        i = j
    return ", ".join(out)


def _exact_step(rate_hz: float, decimals: int) -> int | None:
    """The period in units of 10**-decimals s when it is a whole number, else None. Exact (a
    relative tolerance took 1e9 / 999 = 1001001.001 for 1001001: 1 us of drift per 1000 s)."""
    q = Fraction(10) ** decimals / Fraction(rate_hz)
    return int(q) if q.denominator == 1 else None


def time_decimals(rate_hz: float) -> int:
    """Fewest decimals that print every k / rate exactly (9 if none up to 9 do)."""
    for d in range(0, 10):
        if _exact_step(rate_hz, d) is not None:
            return d
    return 9


def rho_decimals(rate_hz: float, machine) -> int:
    """Decimals of the joint positions: rounding to 10^-d mm adds up to 4 x 10^-d x rate^3 to a
    third difference, kept under JERK_NOISE_SHARE of the smallest jerk limit (7 at 1 kHz and the
    assumed limits), at least RHO_DECIMALS, at most 12."""
    j = float(np.min(machine.joint_jerk_limits))
    need = math.log10(4.0 * rate_hz ** 3 / (JERK_NOISE_SHARE * j))
    return int(min(12, max(RHO_DECIMALS, math.ceil(need - 1e-9))))


def sample_count(cycle_time_s: float, rate_hz: float) -> int:
    """Samples 0 .. n-1 at 1/rate: the last one is the first at or past the end."""
    return int(math.ceil(cycle_time_s * rate_hz - 1e-9)) + 1


def bytes_per_sample(fmt: str, machine, rate_hz: float, cycle_time_s: float, max_line: int = 0) -> int:
    """Bytes one sample takes in ``fmt`` at most: NPZ 36 (t, rho as float64, line as int32); text
    rows as the printer lays them out (sign, integer digits of the widest value, decimals)."""
    nj = machine.kinematics.n_joints
    if fmt == "npz":
        return 8 + nj * 8 + 4
    jmax = float(np.max(np.abs(np.concatenate([machine.joint_min_mm, machine.joint_max_mm]))))
    rho = 1 + len(str(int(jmax))) + 1 + RHO_DECIMALS
    if fmt == "hal":
        return nj * rho + nj                                   # spaces, newline
    t_dec = time_decimals(rate_hz)
    t = len(str(int(max(cycle_time_s, 0.0)) + 1)) + (1 + t_dec if t_dec else 0)
    return t + nj * rho + len(str(int(max(max_line, 0)))) + nj + 2   # commas, newline


def stream_size(fmt: str, machine, rate_hz: float, cycle_time_s: float, max_line: int = 0) -> tuple[int, int]:
    """(samples, bytes) of the setpoint stream of a ``cycle_time_s`` program."""
    n = sample_count(cycle_time_s, rate_hz)
    return n, n * bytes_per_sample(fmt, machine, rate_hz, cycle_time_s, max_line) + 4096   # headers


# 4 ASCII digits of 0..9999, each as one uint32 (its bytes in memory are the digits in order)
_QUADS = np.frombuffer("".join(f"{i:04d}" for i in range(10000)).encode(), dtype=np.uint32)
# a chunk whose rows change layout (a column's digit count or sign) more often than once in
# this many rows is printed through a mask instead of block by block
_ROWS_PER_LAYOUT = 64


def _digits(m: np.ndarray, count: int) -> np.ndarray:
    """(n, count) ASCII digits of the non-negative integers ``m``, zero-padded on the left: four
    digits per division and table lookup."""
    q = -(-count // 4)
    quads = np.empty((len(m), q), np.uint32)
    for k in range(q - 1, -1, -1):
        m, r = np.divmod(m, m.dtype.type(10000))
        quads[:, k] = _QUADS[r]
    return quads.view(np.uint8).reshape(len(quads), 4 * q)[:, 4 * q - count:]


def _scaled(values, decimals: int) -> np.ndarray:
    """The integers a column prints: an integer column as it is (already scaled), a float one
    times 10**decimals, rounded half to even."""
    values = np.asarray(values)
    if np.issubdtype(values.dtype, np.integer):
        return values.astype(np.int64)
    return np.rint(values * 10.0 ** decimals).astype(np.int64)


class _Column:
    """One column of a chunk, split as it is printed: sign, integer part, decimals."""

    def __init__(self, values, decimals: int):
        scaled = _scaled(values, decimals)
        self.decimals = decimals
        self.negative = scaled < 0          # -0.0000001 prints as 0.000000, not -0.000000
        mag = np.abs(scaled).astype(np.uint64)
        if len(mag) and int(mag.max()) < 2 ** 32 and 10 ** decimals < 2 ** 32:
            mag = mag.astype(np.uint32)     # 32-bit division is the faster one
        if decimals:
            self.whole, self.fraction = np.divmod(mag, mag.dtype.type(10 ** decimals))
        else:
            self.whole, self.fraction = mag, None
        top = int(self.whole.max()) if len(mag) else 0
        self.max_digits = len(str(top))
        self.digits = np.ones(len(mag), np.int8)     # of the integer part, per row
        for k in range(1, self.max_digits):
            self.digits += self.whole >= self.whole.dtype.type(10 ** k)
        self.whole_chars = _digits(self.whole, self.max_digits)
        self.fraction_chars = _digits(self.fraction, decimals) if decimals else None


def format_rows(columns, decimals, sep: bytes = b",", compiled: bool = False) -> bytes:
    """Rows of numbers as text: columns is a list of (n,) arrays, decimals per column; each printed
    in fixed point, joined by ``sep``, rows ended by a newline. Integer columns are taken as already
    scaled (value = int / 10**decimals), so exact decimal times never pass through floats.

    ``compiled``: printed row by row by ``format_kernel.rows`` (the same bytes; the writer asks for
    it on long streams). Else in numpy: rows come in runs of one layout (the same digit count and
    sign in every column: joint positions and times change digit count rarely), each printed as a
    block of fixed-width rows; a chunk with too many runs goes through a byte mask instead."""
    n = len(columns[0])
    if n == 0:
        return b""
    if compiled:
        from .format_kernel import rows     # numba loads on first use
        scaled = np.empty((len(columns), n), np.int64)
        for k, (c, d) in enumerate(zip(columns, decimals)):
            scaled[k] = _scaled(c, d)
        d = np.asarray(decimals, np.int64)
        out = np.empty(n * int(np.sum(d + 23)), np.uint8)    # sign, 19 digits, '.', separator
        return out[:rows(scaled, d, sep[0], out)].tobytes()
    cols = [_Column(c, d) for c, d in zip(columns, decimals)]
    ends = [sep[0]] * (len(cols) - 1) + [ord("\n")]
    change = np.zeros(n - 1, bool)
    for c in cols:
        change |= (c.digits[1:] != c.digits[:-1]) | (c.negative[1:] != c.negative[:-1])
    starts = np.r_[0, np.flatnonzero(change) + 1, n]
    if len(starts) - 1 > max(1, n // _ROWS_PER_LAYOUT):
        return _format_masked(cols, ends, n)
    parts = []
    for a, b in zip(starts[:-1].tolist(), starts[1:].tolist()):
        width = sum(int(c.negative[a]) + int(c.digits[a]) + (1 + c.decimals if c.decimals else 0) + 1
                    for c in cols)
        out = np.empty((b - a, width), np.uint8)
        pos = 0
        for c, end in zip(cols, ends):
            if c.negative[a]:
                out[:, pos] = ord("-")
                pos += 1
            k = int(c.digits[a])
            out[:, pos:pos + k] = c.whole_chars[a:b, c.max_digits - k:]
            pos += k
            if c.decimals:
                out[:, pos] = ord(".")
                out[:, pos + 1:pos + 1 + c.decimals] = c.fraction_chars[a:b]
                pos += 1 + c.decimals
            out[:, pos] = end
            pos += 1
        parts.append(out.tobytes())
    return b"".join(parts)


def _format_masked(cols, ends, n: int) -> bytes:
    """``format_rows`` for rows of many layouts: every column at its widest, the unused sign
    slots and leading zeros masked out."""
    width = sum(1 + c.max_digits + (1 + c.decimals if c.decimals else 0) + 1 for c in cols)
    out = np.empty((n, width), np.uint8)
    keep = np.ones((n, width), bool)
    pos = 0
    for c, end in zip(cols, ends):
        out[:, pos] = ord("-")
        keep[:, pos] = c.negative
        pos += 1
        k = c.max_digits
        out[:, pos:pos + k] = c.whole_chars
        keep[:, pos:pos + k] = np.arange(k)[None, :] >= (k - c.digits)[:, None]
        pos += k
        if c.decimals:
            out[:, pos] = ord(".")
            out[:, pos + 1:pos + 1 + c.decimals] = c.fraction_chars
            pos += 1 + c.decimals
        out[:, pos] = end
        pos += 1
    return out[keep].tobytes()


def _times(k0: int, k1: int, rate_hz: float, t_dec: int):
    k = np.arange(k0, k1, dtype=np.int64)
    step = _exact_step(rate_hz, t_dec)
    if step is not None:
        t_scaled = k * step                     # exact decimal times
    else:                                       # nearest 1 ns of k / rate, never accumulated
        t_scaled = np.rint(k / rate_hz * 10 ** t_dec).astype(np.int64)
    return k / rate_hz, t_scaled


def verdict_lines(error_codes, origin_mm=None, simulated: bool = True) -> list[str]:
    """The header lines of a stream written for a program judged NOT OK (``--force``), of one
    placed at an assumed program zero (``origin_mm``: ``ORIGIN_ASSUMED``), and of one whose
    program was not simulated (``--no-sim``: ``NOT_SIMULATED``)."""
    lines = []
    if error_codes:
        lines += ["NOT OK: written with --force although the verification found errors: "
                  + ", ".join(error_codes),
                  "do not stream this file before the findings are resolved"]
    if origin_mm is not None:
        lines.append(f"program zero ASSUMED at {frames.at_machine(origin_mm)} (ORIGIN_ASSUMED): fixture "
                     "the part with program zero there before streaming")
    if not simulated:
        lines.append("NOT SIMULATED (--no-sim, NOT_SIMULATED): collisions with the stock were not checked")
    return lines


def metadata(plan, rate_hz: float, program_name: str | None, n: int, fmt: str, error_codes=(),
             origin_assumed: bool = False, simulated: bool = True) -> dict:
    m = plan.machine
    names, units = joint_columns(m)
    extra = {}
    if m.kinematics.n_joints > 3:
        # every joint's limits in its own unit (the keys below hold the three drives')
        extra = {"origin_mm": None,
                 "part_offset_mm": np.asarray(m.kinematics.part_offset_mm, float).tolist(),
                 "joint_units": dict(zip(names, units)),
                 "joint_limits": {n: {"unit": u, "velocity": float(v), "acceleration": float(a),
                                      "jerk": float(j) if plan.jerk_limited else None}
                                  for n, u, v, a, j in zip(names, units, m.joint_velocity_limits,
                                                           m.joint_acceleration_limits, m.joint_jerk_limits)}}
    return {"verdict": "NOT OK" if error_codes else "OK", "error_codes": list(error_codes),
            "origin_mm": np.asarray(m.program_origin, float).tolist(), "origin_assumed": bool(origin_assumed),
            "simulated": bool(simulated),
            "format": fmt, "rate_hz": rate_hz, "samples": n, "period_s": 1.0 / rate_hz,
            "cycle_time_s": plan.cycle_time_s, "machine": m.name, "machine_source": m.source,
            "program": program_name, "columns": ["t", *names, "line"],
            "units": {"t": "s", "rho": "mm"},
            "joint_velocity_mm_s": np.asarray(m.joint_velocity_mm_s).tolist(),
            "joint_acceleration_mm_s2": np.asarray(m.joint_acceleration_mm_s2).tolist(),
            "joint_jerk_mm_s3": np.asarray(m.jerk_limit_mm_s3).tolist() if plan.jerk_limited else None,
            "jerk_limit_assumed": bool(m.jerk_assumed) if plan.jerk_limited else None,
            "limits_assumed": bool(m.limits_assumed), **extra}


def limits_line(plan) -> str:
    """The joint limits the stream was timed for, and which of them are assumptions (HAL header)."""
    m = plan.machine
    vec = lambda v, f: ", ".join(f.format(x) for x in np.asarray(v, float))  # noqa: E731
    if m.kinematics.n_joints > 3:
        names, units = joint_columns(m)
        per = lambda v, u: ", ".join(f"{n} {x:g} {unit}{u}" for n, x, unit in zip(names, v, units))  # noqa: E731
        text = (f"velocity {per(m.joint_velocity_limits, '/s')}; acceleration "
                f"{per(m.joint_acceleration_limits, '/s^2')}" + (" ASSUMED" if m.limits_assumed else ""))
        if plan.jerk_limited:
            return text + f"; jerk limit {per(m.joint_jerk_limits, '/s^3')}" + (
                " (some ASSUMED)" if m.joint_jerk_assumed else "")
        return text + ", not jerk-limited"
    text = (f"velocity {vec(m.joint_velocity_mm_s, '{:g}')} mm/s, acceleration "
            f"{vec(m.joint_acceleration_mm_s2, '{:g}')} mm/s^2" + (" ASSUMED" if m.limits_assumed else ""))
    if plan.jerk_limited:
        return text + f", jerk limit {vec(m.jerk_limit_mm_s3, '{:g}')} mm/s^3" + (
            " ASSUMED (joints.jerk_mm_s3 not in the machine file)" if m.jerk_assumed else "")
    return text + ", not jerk-limited (--no-jerk-limit)"


def _program_zero(m) -> str:
    """Where program zero is, as the HAL header says it."""
    text = m.kinematics.program_zero_text(m.program_origin)
    return frames.at_machine(m.program_origin) if text is None else text


def write(plan, path, *, fmt: str = "csv", rate_hz: float = 1000.0, extra_columns: bool = False,
          progress=None, program_name: str | None = None, chunk_samples: int = CHUNK_SAMPLES,
          error_codes=(), origin_assumed: bool = False, simulated: bool = True, staged: bool = False,
          compiled="auto") -> dict:
    """Write the plan's joint setpoints to ``path`` (atomically, in chunks). Returns the metadata.
    ``staged``: ``path`` is already an ``OutputSet`` temporary file (``atomic.atomic_write``).
    ``error_codes``: the verdict's error codes when the stream is written for a program judged NOT
    OK (``--force``); they go into the file's header (CSV and HAL ``#`` lines, NPZ metadata), as
    ``origin_assumed`` does (the job placed the program where it fits: the joint positions hold
    for the part fixtured with program zero at ``plan.machine.program_origin`` only), and as
    ``simulated`` False does (``--no-sim``: collisions with the stock were not checked).
    ``compiled``: True, False or "auto" (``_compiled``): the samples computed and printed by the
    compiled kernels, on every core in threads for a long stream; the file is the same bytes."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown setpoint format {fmt!r} (known: {', '.join(FORMATS)})")
    rate_hz = float(rate_hz)
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise ValueError(f"rate must be a positive number of Hz, got {rate_hz}")
    n = sample_count(plan.cycle_time_s, rate_hz)
    meta = metadata(plan, rate_hz, program_name, n, fmt, error_codes, origin_assumed, simulated)
    flagged = "".join(f"# {ln}\n" for ln in verdict_lines(
        error_codes, plan.machine.program_origin if origin_assumed else None, simulated)).encode()
    t_dec = time_decimals(rate_hz)
    # a jerk-limited stream prints enough decimals for its third differences
    r_dec = rho_decimals(rate_hz, plan.machine) if plan.jerk_limited else RHO_DECIMALS
    path = Path(path)
    names, units = joint_columns(plan.machine)
    nj = len(names)
    compiled = _compiled(plan, n, compiled)
    if fmt == "npz":
        _write_npz(plan, path, n, rate_hz, meta, chunk_samples, progress, staged, compiled)
        return meta
    with atomic_write(path, "wb", staged=staged) as f:
        f.write(flagged)
        if fmt == "csv":
            cols = ["t", *names, "line"]
            if extra_columns:
                cols += [f"{c}_dot" for c in names] + [f"{c}_ddot" for c in names]
                meta["columns"] = cols
                meta["units"].update({"rho_dot": "mm/s", "rho_ddot": "mm/s^2"})
            f.write((",".join(cols) + "\n").encode())
        else:
            f.write(f"# orthoglide-post joint setpoints for halstreamer (loadrt streamer cfg={'f' * nj})\n"
                    f"# rate: {rate_hz:g} Hz, period {1.0 / rate_hz:.9g} s, {n} samples, "
                    f"cycle time {plan.cycle_time_s:.6f} s\n"
                    f"# machine: {plan.machine.name}\n"
                    f"# program zero: {_program_zero(plan.machine)}\n"
                    f"# program: {program_name or '-'}\n"
                    f"# limits: {limits_line(plan)}\n"
                    f"# columns: {_unit_groups(names, units)}\n".encode())
        ctx = dict(plan=plan, fmt=fmt, rate_hz=rate_hz, t_dec=t_dec, r_dec=r_dec, nj=nj,
                   extra_columns=extra_columns, chunk=chunk_samples, compiled=compiled)
        for (_, k1), data in _blocks(_text_block, ctx, n, chunk_samples):
            f.write(data)
            if progress:
                progress(k1, n)
    return meta


def _compiled(plan, n: int, compiled="auto") -> bool:
    """Whether the export runs through the compiled kernels: on a 3-coordinate path (the kernels'
    domain; a table machine's angles take the numpy forms), when asked, or by default ("auto")
    from ``EXPORT_COMPILED_MIN`` samples on or once numba is loaded (by a plan that used it: the
    kernels' cached code then loads in milliseconds). Loaded here, before the threads start."""
    if compiled not in (True, False, "auto"):
        raise ValueError(f"compiled: True, False or 'auto', not {compiled!r}")
    if compiled == "auto":
        compiled = n >= EXPORT_COMPILED_MIN or "numba" in sys.modules
    if not compiled or plan.toolpath.a0 is not None:
        return False
    t = np.zeros(1)
    plan.joint_positions(t, compiled=True)
    format_rows([np.zeros(1, np.int64), t], [0, 1], compiled=True)
    return True


def _blocks(fn, ctx, n, chunk):
    """(block, fn(ctx, block)) for blocks covering samples 0 .. n-1, in order. Through the
    compiled kernels, which release the GIL: a chunk each, in a thread per core from
    ``PARALLEL_THREADS_SAMPLES`` samples on. In numpy: for a jerk-limited stream of
    ``PARALLEL_EXPORT_SAMPLES`` samples or more, ``BLOCK_CHUNKS`` chunks each in forked workers
    (measured on flower_mold.nc's 2.9 M samples: 1.03 -> 1.56 M samples/s as CSV, 1.18 -> 1.81 M
    as NPZ; TOPP-RA's, cheap, 4.19 -> 3.91 M and 6.77 -> 5.46 M: the pipes cost more than the
    workers save), else a chunk each here."""
    if ctx["compiled"]:               # threads: a chunk each, from two chunks on
        blocks = [(k0, min(n, k0 + chunk)) for k0 in range(0, n, chunk)]
        return zip(blocks, threaded_map(fn, ctx, blocks, cores() if n >= PARALLEL_THREADS_SAMPLES else 1))
    workers = cores() if n >= PARALLEL_EXPORT_SAMPLES and ctx["plan"].jerk_limited else 1
    step = chunk * (BLOCK_CHUNKS if workers > 1 else 1)
    blocks = [(k0, min(n, k0 + step)) for k0 in range(0, n, step)]
    return zip(blocks, forked_map(fn, ctx, blocks, workers))


def _text_block(ctx, block):
    """The CSV or HAL rows of samples block[0] .. block[1] - 1, chunk by chunk."""
    plan, fmt, rate_hz, t_dec, r_dec, nj = (ctx[k] for k in ("plan", "fmt", "rate_hz", "t_dec", "r_dec", "nj"))
    out = []
    for k0 in range(block[0], block[1], ctx["chunk"]):
        k1 = min(block[1], k0 + ctx["chunk"])
        t, t_scaled = _times(k0, k1, rate_hz, t_dec)
        if fmt == "csv":
            if ctx["extra_columns"]:
                st = plan.state(t)
                rho, line = st.rho, st.line
                extra = [st.rho_dot[:, i] for i in range(nj)] + [st.rho_ddot[:, i] for i in range(nj)]
            else:
                rho, line = plan.joint_positions(t, compiled=ctx["compiled"])
                extra = []
            cols_v = [t_scaled, *(rho[:, i] for i in range(nj)), np.asarray(line, np.int64)] + extra
            decs = [t_dec, *[r_dec] * nj, 0] + [RATE_DECIMALS] * len(extra)
            out.append(format_rows(cols_v, decs, compiled=ctx["compiled"]))
        else:
            rho, _ = plan.joint_positions(t, compiled=ctx["compiled"])
            out.append(format_rows([rho[:, i] for i in range(nj)], [r_dec] * nj, sep=b" ", compiled=ctx["compiled"]))
    return b"".join(out)


def _npz_block(ctx, block):
    """The NPZ's rho and line bytes of samples block[0] .. block[1] - 1, chunk by chunk."""
    rho_parts, line_parts = [], []
    for k0 in range(block[0], block[1], ctx["chunk"]):
        k1 = min(block[1], k0 + ctx["chunk"])
        rho, line = ctx["plan"].joint_positions(np.arange(k0, k1, dtype=np.int64) / ctx["rate_hz"],
                                                compiled=ctx["compiled"])
        rho_parts.append(np.ascontiguousarray(rho, "<f8").tobytes())
        line_parts.append(np.asarray(line, "<i4").tobytes())
    return b"".join(rho_parts), b"".join(line_parts)


def _write_npz(plan, path, n, rate_hz, meta, chunk, progress, staged=False, compiled=False):
    """An .npz numpy can load, streamed array by array into the zip (no array held whole): the
    lines found with the positions wait in a temporary file until their member is written."""
    fmtlib = np.lib.format

    def member(zf, name, dt, shape):
        f = zf.open(name + ".npy", "w", force_zip64=True)
        fmtlib.write_array_header_2_0(f, {"descr": fmtlib.dtype_to_descr(dt), "fortran_order": False,
                                          "shape": shape})
        return f
    with atomic_path(path, staged) as tmp, tempfile.TemporaryFile(dir=Path(tmp).parent) as lines:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
            with member(zf, "t", np.dtype("<f8"), (n,)) as f:
                for k0 in range(0, n, chunk):
                    f.write((np.arange(k0, min(n, k0 + chunk), dtype=np.int64) / rate_hz).astype("<f8").tobytes())
            with member(zf, "rho", np.dtype("<f8"), (n, plan.machine.kinematics.n_joints)) as f:
                ctx = dict(plan=plan, rate_hz=rate_hz, chunk=chunk, compiled=compiled)
                for (_, k1), (rho_bytes, line_bytes) in _blocks(_npz_block, ctx, n, chunk):
                    f.write(rho_bytes)
                    lines.write(line_bytes)
                    if progress:
                        progress(k1, n)
            lines.seek(0)
            with member(zf, "line", np.dtype("<i4"), (n,)) as f:
                shutil.copyfileobj(lines, f, 1 << 20)
            with zf.open("metadata.npy", "w") as f:
                fmtlib.write_array(f, np.array(json.dumps(meta)))


# ------------------------------------------------------------------------------- verification
def read(path):
    """(t, rho (N, n_joints), line) back from a CSV, HAL or NPZ setpoint file (for checks and
    tests): the joint columns are those between t and line in a CSV, every column of a HAL file."""
    path = Path(path)
    if path.suffix == ".npz":
        with np.load(path) as d:
            return d["t"], d["rho"], d["line"]
    with open(path, "rb") as f:
        first = f.readline()
        skip = 1
        while first.startswith(b"# "):       # a forced file's verdict lines
            first = f.readline()
            skip += 1
    if first.startswith(b"t,"):
        li = first.decode().strip().split(",").index("line")
        a = np.loadtxt(path, delimiter=",", skiprows=skip, ndmin=2)
        return a[:, 0], a[:, 1:li], a[:, li].astype(np.int64)
    a = np.loadtxt(path, comments="#", ndmin=2)
    return None, a, None


def finite_difference_ratios(rho, rate_hz: float, machine) -> dict:
    """Peak |rho-dot| / v_max, |rho-ddot| / a_max and |jerk| / jerk limit per joint from positions
    alone (first, second and third differences at the sample rate), the way a drive sees the
    stream; each joint against its own limits (``Machine.joint_velocity_limits``: a table's
    angles in deg/s)."""
    rho = np.asarray(rho, float)
    out = {}
    for order, name, lim in ((1, "velocity", machine.joint_velocity_limits),
                             (2, "acceleration", machine.joint_acceleration_limits),
                             (3, "jerk", machine.joint_jerk_limits)):
        d = np.diff(rho, order, axis=0) * rate_hz ** order
        ratio = np.max(np.abs(d), axis=0) / np.asarray(lim, float) if len(d) else np.zeros(rho.shape[1])
        out[f"joint_{name}_ratio"] = ratio
        out[f"peak_joint_{name}_ratio"] = float(np.max(ratio))
    return out
