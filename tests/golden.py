"""Golden outputs: what the command prints and writes today for the samples and the corpus, so a
restructuring can show that behaviour did not change (``tests/test_golden.py``).

Recorded per program, through the command itself (its options and outputs are the stable surface,
not the library's internals):
- ``--canon``: the SHA-256 of the text, or the first line of the error;
- a run at the default options with ``--no-sim`` (the samples with the simulation), setpoints at
  a fixed 100 Hz: the JSON report without timings and temporary paths, or the error line; the
  setpoint file's SHA-256, its row count and 65 evenly spaced rows.

Regenerate after an intended change, and say in the commit which entries changed and why:

    python tests/golden.py --update
"""
from __future__ import annotations

import functools
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT / ".." / "shared" / "corpus"
GOLDEN = ROOT / "tests" / "data" / "golden.json"
RATE_HZ = "100"
SAMPLED_ROWS = 65
PROGRAM_SUFFIXES = (".nc", ".ngc", ".gcode")
# the simulation is slow on the big CAM files: only the samples run it
SIMULATED_FOLDERS = ("samples",)


def folders() -> dict[str, Path]:
    out = {"samples": ROOT / "samples"}
    for name in ("programs", "programs-more"):
        if (CORPUS / name).is_dir():
            out[name] = (CORPUS / name).resolve()
    return out


def programs(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix in PROGRAM_SUFFIXES and p.is_file())


def _command() -> list[str]:
    return [sys.executable, "-m", "orthoglide_cam"]


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def canon_digest(path: Path) -> dict:
    r = subprocess.run([*_command(), str(path), "--canon"], capture_output=True, text=True,
                       env=_env(), timeout=600)
    if r.returncode != 0:
        return {"exit": r.returncode, "error": _error_line(r.stderr, path)}
    # warnings name the program by its path: the folders are taken out, as from the reports, so
    # that the digest is the same in every checkout
    text = _unplaced(r.stdout)
    return {"exit": 0, "sha256": hashlib.sha256(text.encode()).hexdigest(),
            "lines": text.count("\n")}


def _error_line(stderr: str, path: Path) -> str:
    """The error line for this program, with the folder taken out (runs happen in other places)."""
    for line in stderr.splitlines():
        if path.name in line and "error" in line:
            return _unplaced(line)
    # The error may name another file (a called subprogram): its folder differs between checkouts too.
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    return _unplaced(lines[-1]) if lines else ""


@functools.lru_cache(maxsize=None)
def _places() -> tuple[str, ...]:
    """The folders a run names that differ between checkouts (CI clones elsewhere), longest first:
    the checkout's and the corpus's, as given and resolved."""
    places = {str(ROOT), str(CORPUS), str(CORPUS.resolve()), *map(str, folders().values())}
    return tuple(sorted((p + os.sep for p in places), key=len, reverse=True))


def _unplaced(value):
    """``value`` (a string, or lists and dicts of them) with the folders of ``_places`` taken out."""
    if isinstance(value, str):
        for p in _places():
            value = value.replace(p, "")
        return value
    if isinstance(value, list):
        return [_unplaced(v) for v in value]
    if isinstance(value, dict):
        return {k: _unplaced(v) for k, v in value.items()}
    return value


def _clean_report(rep: dict) -> dict:
    rep = _unplaced(json.loads(json.dumps(rep)))
    rep.pop("timings_s", None)
    rep.pop("peak_rss_mb", None)
    rep.pop("outputs", None)
    # views of what is compared already (the plan, the reach check): where the seconds go, and
    # --origin best's comparison (none without it)
    rep.pop("time_accounting", None)
    if rep.get("placement") is None:
        rep.pop("placement", None)
    rep["program"] = Path(rep["program"]).name
    motion = rep.get("motion") or {}
    starts = motion.get("line_start_times_s")
    if isinstance(starts, dict):      # thousands of lines: keep the count and 33 of them
        keys = list(starts)
        picks = sorted({round(i * (len(keys) - 1) / 32) for i in range(33)}) if keys else []
        motion["line_start_times_s"] = {"count": len(keys), "sampled": {keys[i]: starts[keys[i]] for i in picks}}
    stock = rep.get("stock") or {}
    if isinstance(stock.get("source"), str):
        stock["source"] = Path(stock["source"]).name
    return rep


def setpoint_digest(path: Path) -> dict:
    data = path.read_bytes()
    rows = data.decode().splitlines()
    header = [r for r in rows if not r[:1].isdigit() and not r[:1] == "-"]
    body = [r for r in rows if r[:1].isdigit() or r[:1] == "-"]
    n = len(body)
    picks = sorted({round(i * (n - 1) / (SAMPLED_ROWS - 1)) for i in range(SAMPLED_ROWS)}) if n else []
    return {"sha256": hashlib.sha256(data).hexdigest(), "rows": n, "header": header,
            "sampled": {str(i): [float(v) for v in body[i].split(",")] for i in picks}}


def run_digests(folder_name: str, folder: Path) -> dict:
    """One batch run of the folder's programs through the command: JSON per program and setpoints."""
    parts = programs(folder)
    out: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        args = [*_command(), *map(str, parts), "--json", "-o", tmp, "--rate", RATE_HZ, "-q"]
        if folder_name not in SIMULATED_FOLDERS:
            args.append("--no-sim")
        r = subprocess.run(args, capture_output=True, text=True, env=_env(), cwd=tmp, timeout=3000)
        reports = json.loads(r.stdout) if r.stdout.strip() else []
        if isinstance(reports, dict):
            reports = [reports]
        by_name = {Path(rep["program"]).name: rep for rep in reports}
        for p in parts:
            rep = by_name.get(p.name)
            if rep is None:
                out[p.name] = {"exit": 2, "error": _error_line(r.stderr, p)}
                continue
            entry = {"exit": 0 if rep["ok"] else 1, "report": _clean_report(rep)}
            sp = Path(tmp) / (p.name + ".setpoints.csv")
            if sp.exists():
                entry["setpoints"] = setpoint_digest(sp)
            out[p.name] = entry
    return out


def collect(only: str | None = None) -> dict:
    result = {}
    for name, folder in folders().items():
        if only and name != only:
            continue
        runs = run_digests(name, folder)
        result[name] = {p.name: {"canon": canon_digest(p), **runs[p.name]} for p in programs(folder)}
    return result


if __name__ == "__main__":
    if "--update" not in sys.argv:
        sys.exit("usage: python tests/golden.py --update   (rewrites tests/data/golden.json)")
    GOLDEN.parent.mkdir(exist_ok=True)
    data = collect()
    GOLDEN.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN}: " + ", ".join(f"{k} {len(v)}" for k, v in data.items()))
