"""The HTML report's 3D view and listing in a real browser: Debian's Chromium driven by selenium
through Debian's chromedriver, offline, WebGL by SwiftShader. Skipped where either is missing.

Set ORTHOGLIDE_DOC_SHOTS=1 to write the screenshots in docs/images/ (docs/report.md shows them)."""
from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import wait_until
from orthoglide_cam.job import JobOptions, run_job
from orthoglide_cam.output import setpoints

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT / ".." / "shared" / "corpus" / "programs"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")
try:
    import selenium  # noqa: F401
except ImportError:        # pragma: no cover - the test extra installs it
    selenium = None

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(CHROMIUM is None or DRIVER is None or selenium is None,
                                 reason="chromium, chromedriver or selenium not installed")]


@pytest.fixture(scope="module")
def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    o = webdriver.ChromeOptions()
    for a in ("--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
              "--window-size=1400,1000", "--disable-background-networking", "--disable-component-update",
              "--no-first-run", "--disable-sync"):
        o.add_argument(a)
    o.binary_location = CHROMIUM
    o.set_capability("goog:loggingPrefs", {"browser": "ALL", "performance": "ALL"})
    d = webdriver.Chrome(service=Service(DRIVER), options=o)
    yield d
    d.quit()


def report_of(program, tmp_path, **kw):
    """The job's report with its CSV stream (the verdict OK, or forced)."""
    html = tmp_path / (Path(program).name + ".html")
    res = run_job(program, JobOptions(html_path=str(html), out_dir=str(tmp_path), force=True, **kw))
    csv = tmp_path / (Path(program).name + ".setpoints.csv")
    return res, html, csv


def open_report(d, html):
    d.get_log("browser")
    d.get_log("performance")          # this page's entries only
    d.get(html.as_uri())
    for _ in range(300):
        if d.execute_script("return !!(window.VIEW && window.VIEW.ready)"):
            break
        time.sleep(0.05)
    assert d.execute_script("return !!(window.VIEW && window.VIEW.ready)"), "the viewer did not start"


def canvas_pixels(d, path):
    import matplotlib.image as mpimg
    el = d.find_element("css selector", "#view3d canvas")
    d.execute_script("arguments[0].scrollIntoView()", el)
    el.screenshot(str(path))
    return mpimg.imread(str(path))[..., :3]


def no_errors_and_offline(d):
    import json
    errors = [e for e in d.get_log("browser") if e["level"] == "SEVERE"]
    assert not errors, errors
    urls = []
    for e in d.get_log("performance"):
        msg = json.loads(e["message"])["message"]
        if msg["method"] == "Network.requestWillBeSent":
            urls.append(msg["params"]["request"]["url"])
    assert urls and all(u.startswith(("file:", "data:")) for u in urls), [u[:80] for u in urls]


def check_view(d, res, html, csv, tmp_path, shot=None):
    open_report(d, html)
    # the canvas shows something: not blank, and coloured (the path, the part, the stock)
    img = canvas_pixels(d, tmp_path / "canvas.png")
    assert np.mean(img.sum(axis=2) < 2.9) > 0.01
    assert np.mean(img.std(axis=2) > 0.08) > 0.001
    if shot:
        d.find_element("id", "viewer-wrap").screenshot(str(shot))
    # the colour-by selector recolours the path
    from selenium.webdriver.support.ui import Select
    before = d.execute_script("return window.VIEW.colours()")
    Select(d.find_element("id", "colour-by")).select_by_value("binding")
    after = d.execute_script("return window.VIEW.colours()")
    assert d.execute_script("return window.VIEW.colourMode()") == "binding"
    assert len(before) == len(after) > 0 and before != after
    # the time slider puts the tool marker on the stream's setpoint at that time (from the CSV)
    t, rho, _ = setpoints.read(csv)
    n = d.execute_script("return window.VIEW.samples")
    for i in (n // 3, n - 1):
        d.execute_script("const s = document.getElementById('time-slider'); s.value = arguments[0];"
                         "s.dispatchEvent(new Event('input'));", i)
        ti = d.execute_script("return window.VIEW.time(arguments[0])", i)
        k = int(round(ti * res.machine.servo_rate_hz))
        assert t[k] == pytest.approx(ti, abs=1e-9)
        want = res.machine.to_program(res.machine.fk(rho[k:k + 1]), 0.0)[0]
        got = d.execute_script("return window.VIEW.marker()")
        np.testing.assert_allclose(got, want, atol=2e-3)
        assert f"t = {ti:.3f} s" in d.find_element("id", "time-label").text
    no_errors_and_offline(d)


def click_a_finding(d, res):
    """Clicking a finding with a line selects and shows that line in the listing and centres the
    3D view on where the line starts."""
    items = d.find_elements("css selector", ".finding[data-k]")
    k = next(i for i, f in enumerate(res.findings) if f.line is not None)
    line = res.findings[k].line
    items[k].click()
    assert d.execute_script("return window.VIEW.selected()") == line
    row = d.find_element("css selector", f".gline[data-line='{line}']")
    assert "sel" in row.get_attribute("class")
    box = d.find_element("id", "listing")
    top = d.execute_script("return arguments[0].offsetTop - arguments[1].scrollTop", row, box)
    assert 0 <= top <= box.size["height"] - 16
    start = res.plan.line_start_s[list(res.plan.line_numbers).index(line)]
    want = res.plan.tip_position(np.array([start]))[0]
    np.testing.assert_allclose(d.execute_script("return window.VIEW.target()"), want, atol=1e-3)
    assert f"line {line}:" in d.find_element("id", "line-info").text
    return line


def shot_path(name):
    if os.environ.get("ORTHOGLIDE_DOC_SHOTS"):
        (ROOT / "docs" / "images").mkdir(exist_ok=True)
        return ROOT / "docs" / "images" / name
    return None


def test_the_report_of_a_sample_in_chromium(browser, tmp_path):
    """rapid-into-stock.nc (NOT OK, its stream forced): the view renders, colours, follows the
    slider and the CSV, a finding click finds its line, and the page asks nothing of a network."""
    res, html, csv = report_of(ROOT / "samples" / "rapid-into-stock.nc", tmp_path)
    assert not res.ok and csv.exists()
    check_view(browser, res, html, csv, tmp_path, shot_path("report-3d-sample.png"))
    assert click_a_finding(browser, res) == 11          # RAPID_INTO_STOCK, the error, listed first
    # clicking a line of the listing selects it too
    row = browser.find_element("css selector", ".gline[data-line='8']")
    row.click()
    assert browser.execute_script("return window.VIEW.selected()") == 8


def test_the_report_of_a_corpus_cam_program_in_chromium(browser, tmp_path):
    """A corpus CAM program (buildbotics.gcode with its CAMotics project: its stock overhangs the
    cube at the centre, so it is placed where it fits, ORIGIN_ASSUMED at line 7): the same checks,
    and its finding's click."""
    prog = CORPUS / "buildbotics.gcode"
    if not prog.exists():
        pytest.skip("shared corpus absent")
    part = tmp_path / prog.name
    shutil.copy(prog, part)
    side = prog.with_suffix(".camotics.json")
    if side.exists():
        shutil.copy(side, tmp_path / side.name)
    res, html, csv = report_of(part, tmp_path)
    check_view(browser, res, html, csv, tmp_path, shot_path("report-3d-corpus.png"))
    assert any(f.line is not None for f in res.findings)
    click_a_finding(browser, res)


def test_a_long_programs_listing_stays_virtual(browser, tmp_path):
    """40,000 lines: the listing holds only the rows in view (the page stays light), and a
    line far down is brought into view, highlighted, with its own text."""
    prog = tmp_path / "raster.nc"
    rows = ["G21 G90 G64 P0.01", "G0 Z5", "G0 X-20 Y-20", "G1 Z-1 F600", "F2400"]
    for j in range(40):
        for i in range(1000):
            x = -20.0 + 40.0 * (i if j % 2 == 0 else 999 - i) / 999
            rows.append(f"X{x:.4f} Y{-20.0 + j:.4f} Z{-1.0 - 0.2 * np.sin(x / 5.0):.4f}")
    rows += ["G0 Z5", "M2"]
    prog.write_text("\n".join(rows) + "\n")
    html = tmp_path / "raster.html"
    run_job(prog, JobOptions(html_path=str(html), write_setpoints=False, simulate=False))
    open_report(browser, html)
    assert browser.execute_script("return document.querySelectorAll('.gline').length") < 200
    line = 35_003
    browser.execute_script("window.VIEW.selectLine(arguments[0])", line)

    def row_state():
        # one script reads the row: the listing re-renders its rows as it scrolls, so a row
        # element found by one call may be gone by the next (a slow machine showed it)
        return browser.execute_script(
            "const r = document.querySelector(\".gline[data-line='\" + arguments[0] + \"']\");"
            "const box = document.getElementById('listing');"
            "return r ? [r.className, r.textContent, r.offsetTop - box.scrollTop, box.clientHeight] : null;", line)
    assert wait_until(lambda: (st := row_state()) is not None and "sel" in st[0], 10.0)
    cls, text, top, height = row_state()
    assert "sel" in cls and rows[line - 1] in text
    assert 0 <= top <= height - 16
    assert browser.execute_script("return document.querySelectorAll('.gline').length") < 200
    no_errors_and_offline(browser)
