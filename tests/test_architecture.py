"""The package's plan holds: the stages reach the mechanism only through the kinematics
interface, and imports flow one way (no cycle among the package's modules, counting the imports
inside functions too)."""
from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "orthoglide_cam"


def _modules() -> dict[str, Path]:
    out = {}
    for p in PKG.rglob("*.py"):
        parts = list(p.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """Package modules ``name`` imports, at module level or inside functions."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for alias in node.names:
                sub = f"{mod}.{alias.name}"
                found.add(sub if sub in known else mod)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
    return {m for m in found if m in known and m != name}


def test_no_import_cycle():
    mods = _modules()
    known = set(mods)
    graph = {m: _imports(m, p, known) for m, p in mods.items()}
    # a package's __init__ re-exporting its modules is not a dependency of those modules on it
    for m in graph:
        graph[m] = {d for d in graph[m] if not m.startswith(d + ".")}
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycles.append(stack[stack.index(d):] + [d])
            elif d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_the_stages_ask_the_kinematics_interface_not_which_machine():
    outside = [p for p in PKG.rglob("*.py") if "kinematics" not in p.relative_to(PKG).parts]
    probe = re.compile(r"has_table|getattr\(.*kinematics")
    orthoglide_words = re.compile(r"\b(psi_bounds|leg_length\w*|in_ik_domain)\b")
    hits = []
    for p in outside:
        for i, line in enumerate(p.read_text().splitlines(), 1):
            if probe.search(line) or orthoglide_words.search(line):
                hits.append(f"{p.relative_to(ROOT)}:{i}: {line.strip()}")
    assert not hits, "\n".join(hits)


def test_no_test_only_code_in_the_package():
    # the rs274 oracles (the reader of its canonical text, the comparison) live in tests/
    text = "\n".join(p.read_text() for p in PKG.rglob("*.py"))
    assert "def read_canon" not in text and not (PKG / "gcode" / "reference.py").exists()


def test_both_planners_give_the_plan_protocol(tmp_path):
    """TOPP-RA's plan and the jerk-limited one offer every member of ``timing.base.Plan``, which
    is all the stream check, the writers and the reports read."""
    import typing

    from orthoglide_cam.job import JobOptions, run_job
    from orthoglide_cam.timing.base import Plan
    part = tmp_path / "p.nc"
    part.write_text("G21 G90\nG0 X0 Y0 Z10\nG1 X30 Y10 F1200\nG2 X40 Y20 I0 J10\nG0 Z20\nM2\n")
    members = [m for m in typing.get_type_hints(Plan)] + [
        m for m, v in vars(Plan).items() if not m.startswith("_") and (callable(v) or isinstance(v, property))]
    for jerk in (False, True):
        res = run_job(part, JobOptions(write_setpoints=False, simulate=False, jerk_limit=jerk))
        assert res.plan.jerk_limited is jerk and isinstance(res.plan, Plan)
        missing = [m for m in members if not hasattr(res.plan, m)]
        assert not missing, (type(res.plan).__name__, missing)
        assert (res.plan.peak_joint_jerk_ratio is None) is (not jerk)
        assert (res.plan.cycle_time_s_without_jerk_limit is None) is (not jerk)


def test_one_rule_says_when_a_compiled_kernel_runs():
    """``compiled.use_compiled``: True and False as asked, "auto" from the size on, or once the
    kernel's own module is loaded (numba alone is not enough: a forked worker would load the
    kernel module in every fork), anything else refused."""
    import subprocess
    import sys
    code = ("from orthoglide_cam.compiled import use_compiled as u\n"
            "k = 'orthoglide_cam.timing.filter_kernels'\n"
            "assert u(True, 0, 10, k) and not u(False, 99, 10, k)\n"
            "assert not u('auto', 9, 10, k) and u('auto', 10, 10, k)\n"
            "import numba\n"
            "assert not u('auto', 0, 10, k)\n"
            "import orthoglide_cam.timing.filter_kernels\n"
            "assert u('auto', 0, 10, k)\n"
            "try:\n    u('yes', 0, 10, k)\nexcept ValueError:\n    pass\nelse:\n    raise SystemExit('accepted')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       cwd=str(PKG.parent))
    assert r.returncode == 0, r.stderr


def test_numbas_cache_is_keyed_by_every_kernel_modules_source(tmp_path):
    """numba keys a kernel's cache by its own file alone, and the kernels inline helpers from
    other files: the cache folder (``compiled.cache_dir``) is named by a digest of every kernel
    module, so changing a helper's file (filter_kernels.py, not stream_kernels.py) moves it; every
    module that compiles a kernel is one the digest reads (``*kernel*.py``) and imports
    ``compiled`` (which sets the folder) before its first kernel, numba imported first or not."""
    import shutil
    import subprocess
    import sys
    from orthoglide_cam import compiled
    copy = tmp_path / "orthoglide_cam"
    shutil.copytree(PKG, copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert compiled.cache_dir(copy, "/c").name == compiled.cache_dir(PKG, "/c").name
    helper = copy / "timing" / "filter_kernels.py"
    helper.write_text(helper.read_text() + "\n# a helper changed\n")
    assert compiled.cache_dir(copy, "/c").name != compiled.cache_dir(PKG, "/c").name
    # the user's folder is the base, once: a child process inherits the folder this one set
    mine = compiled.cache_dir(PKG, "/c")
    assert mine.parent.as_posix() == "/c" and compiled.cache_dir(PKG, str(mine)) == mine
    kernels = sorted(p for p in PKG.rglob("*.py") if re.search(r"@(njit|loop_kernel)\b|= njit\(", p.read_text()))
    assert kernels and all("kernel" in p.name or p.name == "compiled.py" for p in kernels), kernels
    for first in ("", "import numba\n"):
        code = (first + "import numba.core.config as c\nfrom orthoglide_cam import compiled\n"
                "import orthoglide_cam.timing.stream_kernels, orthoglide_cam.timing.topp_kernel\n"
                "import orthoglide_cam.kinematics.orthoglide_kernels, orthoglide_cam.path.merge_kernel\n"
                "import orthoglide_cam.output.format_kernel, orthoglide_cam.sim.material_top_kernel\n"
                "assert c.CACHE_DIR == str(compiled.cache_dir()), c.CACHE_DIR\n")
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=str(PKG.parent),
                           env={k: v for k, v in __import__("os").environ.items() if k != "NUMBA_CACHE_DIR"})
        assert r.returncode == 0, r.stderr
    for p in kernels:
        if p.name != "compiled.py":
            assert re.search(r"^from \.\.(compiled)? import (compiled|loop_kernel)", p.read_text(), re.M), p
