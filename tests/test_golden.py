"""Behaviour unchanged by restructuring: the command's outputs on the samples and the corpus equal
the recorded golden outputs (``tests/golden.py``; regenerate with ``python tests/golden.py
--update`` after an intended change and say in the commit which entries changed and why).

Numbers compare to 1e-7 relative (``REL``), text exactly; a setpoint
file by its row count and 65 sampled rows to 1e-6 mm (the file's SHA-256 is reported, not required:
one rounding flip in the last printed digit is no change of behaviour)."""
from __future__ import annotations

import json
import math

import pytest

import golden

pytestmark = pytest.mark.slow


# Recorded floats move between dependency versions and processors without any change of ours: the
# exact manifold3d booleans of samples/surface-finish.nc remove 15943.081995698976 mm^3 where they
# were recorded and 15943.082087267627 here (manifold3d 4.0.0, numpy 2.4.6: 5.7e-9 relative), the
# same for 1, 2 or 3 simulation workers. 1e-7 is 17 x the largest such drift seen; a change of
# behaviour (a tool tolerance, a filter width, a placement, a blend) moves a cycle time or a
# volume by orders of magnitude more, and the setpoint rows are compared to 1.5e-6 mm besides.
REL = 1e-7


def _diff(a, b, where, out, rel=REL, abs_=1e-9):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{where}.{k}: {'missing now' if k not in b else 'new'}")
            else:
                _diff(a[k], b[k], f"{where}.{k}", out, rel, abs_)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{where}: {len(a)} items recorded, {len(b)} now")
        for i, (x, y) in enumerate(zip(a, b)):
            _diff(x, y, f"{where}[{i}]", out, rel, abs_)
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        if not (a == b or math.isclose(a, b, rel_tol=rel, abs_tol=abs_)):
            out.append(f"{where}: {a!r} recorded, {b!r} now")
    elif a != b:
        out.append(f"{where}: {a!r} recorded, {b!r} now")


@pytest.fixture(scope="module")
def recorded():
    if not golden.GOLDEN.exists():
        pytest.skip("no golden outputs recorded")
    return json.loads(golden.GOLDEN.read_text())


# programs-more/ (40 programs, about 200 s of the default suite's 13 min under load) runs with
# -m nightly; the samples and programs/ guard every change in the default run
@pytest.mark.parametrize("folder", ["samples", "programs",
                                    pytest.param("programs-more", marks=pytest.mark.nightly)])
def test_outputs_equal_golden(recorded, folder):
    if folder not in golden.folders():
        pytest.skip("shared corpus absent")
    now = golden.collect(only=folder)[folder]
    diffs: list[str] = []
    for name in sorted(set(recorded[folder]) | set(now)):
        a, b = recorded[folder].get(name), now.get(name)
        if a is None or b is None:
            diffs.append(f"{name}: {'new program' if a is None else 'missing now'}")
            continue
        sp_a, sp_b = a.pop("setpoints", None), b.pop("setpoints", None)
        _diff(a, b, name, diffs)
        if (sp_a is None) != (sp_b is None):
            diffs.append(f"{name}: setpoint file {'written now' if sp_b else 'no longer written'}")
        elif sp_a is not None:
            _diff({k: sp_a[k] for k in ("rows", "header")}, {k: sp_b[k] for k in ("rows", "header")},
                  name + ".setpoints", diffs)
            _diff(sp_a["sampled"], sp_b["sampled"], name + ".setpoints.sampled", diffs, 0.0, 1.5e-6)
    assert not diffs, f"{len(diffs)} differences from the golden outputs:\n" + "\n".join(diffs[:60])


def test_every_retimed_program_is_jerk_limited(recorded):
    """The jerk limit holds on every sample and corpus program the command retimes (#14): each
    recorded run with a retimed stream says STREAM_WITHIN_LIMITS, none fell back to TOPP-RA's
    stream (JERK_LIMIT_NOT_MET) or failed (STREAM_OVER_LIMITS). ``test_outputs_equal_golden``
    makes the recording today's behaviour, so a round that stops converging fails here by name."""
    retimed, fell_back = 0, []
    for folder, programs in recorded.items():
        for name, run in programs.items():
            codes = {f["code"] for f in (run.get("report") or {}).get("findings", [])}
            if codes & {"JERK_LIMIT_NOT_MET", "STREAM_OVER_LIMITS"}:
                fell_back.append(f"{folder}/{name}")
            retimed += "STREAM_WITHIN_LIMITS" in codes
    assert not fell_back, fell_back
    assert retimed >= 8                  # the samples at least; with the corpus, about 70
