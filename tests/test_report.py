"""The HTML report: every figure type present, self-contained, and it renders in Chromium."""
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from orthoglide_cam.report import job_report as rep
from orthoglide_cam.job import JobOptions, run_job

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

SECTIONS = ["Summary", "Findings", "The part and the path in 3D, and the program", "Tool path in the workspace cube",
            "Joint position, velocity and acceleration", "Tool speed and programmed feed",
            "Velocity factors and condition number along the path", "Where the time goes",
            "The machined part", "Timings and memory"]


@pytest.fixture(scope="module")
def pocket_report(tmp_path_factory):
    d = tmp_path_factory.mktemp("rep")
    res = run_job(ROOT / "samples" / "rapid-into-stock.nc", JobOptions(write_setpoints=False))
    data = rep.build_json(res)
    html_path = d / "r.html"
    rep.write_html(res, data, html_path)
    return res, data, html_path


def test_peak_memory_per_stage(pocket_report):
    """Each timed stage has the process's peak resident memory at its end, never falling (a peak
    so far), and the simulation's workers have theirs when the simulation ran in workers."""
    res, data, path = pocket_report
    peaks = data["peak_rss_mb"]
    stages = list(data["timings_s"])
    assert stages and all(peaks[s] > 20 for s in stages)      # numpy alone takes more
    assert [peaks[s] for s in stages] == sorted(peaks[s] for s in stages)
    if res.sim.worker_peak_mb:
        assert peaks["simulation_workers"] == pytest.approx(res.sim.worker_peak_mb, abs=0.05)
    assert "peak memory so far" in path.read_text()


def test_every_stage_of_a_long_run_has_a_bar_and_its_time(tmp_path):
    """The body check and the report (the HTML page's 3D view and figures: 15 s on the 60k-motion
    relief, which showed no bar and no time) report progress from 0 to their end, in order, like
    every other stage, and have their time and peak memory in the JSON and the summary."""
    from click.testing import CliRunner
    from orthoglide_cam.cli import main
    seen = {}
    html_path, json_path = tmp_path / "r.html", tmp_path / "r.json"
    res = run_job(ROOT / "samples" / "rapid-into-stock.nc",
                  JobOptions(write_setpoints=False, html_path=html_path, json_path=json_path,
                             progress=lambda stage, done, total: seen.setdefault(stage, []).append((done, total))))
    for stage in ("parse", "checks", "plan", "simulate", "body", "report"):
        calls = seen[stage]
        done, total = zip(*calls)
        assert len(set(total)) == 1 and list(done) == sorted(done), (stage, calls)
        assert done[-1] == total[0], (stage, calls)
    assert seen["report"][0] == (0, 1 + rep.html_steps(res)) and len(seen["report"]) == 2 + rep.html_steps(res)
    assert rep.html_steps(res) == len(SECTIONS) - 2          # the tables, then each picture
    written = json.loads(json_path.read_text())
    for d in (res.timings_s, written["timings_s"], res.report["timings_s"]):
        assert list(d)[-1] == "report" and d["report"] > 0
    assert written["peak_rss_mb"]["report"] >= written["peak_rss_mb"]["simulate"]
    r = CliRunner().invoke(main, [str(ROOT / "samples" / "rapid-into-stock.nc"), "-o", str(tmp_path), "-v"])
    assert "body " in r.output.split("timings:")[1].splitlines()[0] and " report " in r.output.split("timings:")[1]


def test_the_parts_simplifications_in_a_worker_are_this_processs(monkeypatch, tmp_path):
    """The report's simplifications of the part, started in a worker process while the job goes
    on (``Simplifying``), are the steps this process would make, to the bit; a job writing the
    page starts them after the simulation, and the worker's peak memory is in the report."""
    from orthoglide_cam.report import view3d
    from orthoglide_cam.sim.workers import Simplifying, mesh_arrays, simplify_chain
    res = run_job(ROOT / "samples" / "pocket-helical.nc", JobOptions(write_setpoints=False))
    part = res.sim.part
    budget = part.num_tri() // 4
    ahead = Simplifying(part, budget).steps()
    from orthoglide_cam.sim.workers import from_arrays
    here = simplify_chain([(0.0, from_arrays(*mesh_arrays(part)))], budget)[1:]     # as the worker starts
    assert len(ahead) == len(here) >= 2 and here[-1][1].num_tri() <= budget
    for (e_a, s_a), (e_h, s_h) in zip(ahead, here):
        assert e_a == e_h
        for a, b in zip(mesh_arrays(s_a), mesh_arrays(s_h)):
            np.testing.assert_array_equal(a, b)
    monkeypatch.setattr(view3d, "MAX_PART_TRIANGLES", budget)
    monkeypatch.setattr(rep, "PICTURE_TRIANGLES", budget)
    res = run_job(ROOT / "samples" / "pocket-helical.nc",
                  JobOptions(write_setpoints=False, html_path=tmp_path / "r.html"))
    assert res.peak_rss_mb["report_worker"] > 20 and "_simplifying" not in res.sim.__dict__
    chain = res.sim._simplified
    assert [e for e, _ in chain[1:]] == [e for e, _ in here]
    solid, err = view3d.simplified_part(res.sim, budget)
    assert err == here[-1][0] and np.array_equal(mesh_arrays(solid)[1], mesh_arrays(here[-1][1])[1])
    assert "<h2>The machined part</h2>" in (tmp_path / "r.html").read_text()
    # a worker that cannot start: no steps, and the page's part is simplified here, the same
    from orthoglide_cam.errors import OrthoglideError
    from orthoglide_cam.sim import workers

    def no_worker(n):
        raise OrthoglideError("no worker")
    monkeypatch.setattr(workers, "_WorkerPool", no_worker)
    assert Simplifying(part, budget).steps() == []
    res.sim.__dict__.pop("_simplified")
    view3d.simplify_ahead(res.sim, budget)
    solid2, err2 = view3d.simplified_part(res.sim, budget)
    assert err2 == err and np.array_equal(mesh_arrays(solid2)[1], mesh_arrays(solid)[1])


def test_the_time_accounting_is_made_for_its_readers_only(tmp_path):
    """The JSON file and the HTML page read the time accounting; a run that writes neither
    leaves it out (null) and prints the same summary."""
    prog = ROOT / "samples" / "drill-canned.nc"
    bare = run_job(prog, JobOptions(write_setpoints=False, simulate=False))
    assert bare.report["time_accounting"] is None
    json_path = tmp_path / "r.json"
    full = run_job(prog, JobOptions(write_setpoints=False, simulate=False, json_path=json_path))
    acc = json.loads(json_path.read_text())["time_accounting"]
    assert acc is not None and acc == json.loads(json.dumps(full.report["time_accounting"]))
    def text(summary):      # but for the lines naming the output files
        return [ln for ln in summary.splitlines() if not ln.lstrip().startswith(("json:",))]
    assert text(bare.summary) == text(full.summary)


def test_the_tool_path_figure_draws_the_pieces_as_polylines():
    """``polylines``: segments that join are one line; a NaN row lifts the pen before one that
    starts elsewhere; every segment's ends are on it."""
    segs = np.array([[[0, 0, 0], [1, 0, 0]], [[1, 0, 0], [2, 0, 0]], [[5, 5, 5], [6, 6, 6]],
                     [[6, 6, 6], [7, 7, 7]], [[0, 1, 0], [0, 2, 0]]], float)
    line = rep.polylines(segs)
    expect = [[0, 0, 0], [1, 0, 0], [2, 0, 0], [np.nan] * 3, [5, 5, 5], [6, 6, 6], [7, 7, 7], [np.nan] * 3,
              [0, 1, 0], [0, 2, 0]]
    np.testing.assert_array_equal(line, expect)
    np.testing.assert_array_equal(rep.polylines(segs[:1]), segs[0])
    assert rep.polylines(np.zeros((0, 2, 3))).shape == (0, 3)
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(40, 3))
    segs = np.stack([pts[:-1], pts[1:]], 1)[rng.permutation(39)]      # some join, most do not
    line = rep.polylines(segs)
    pen = np.flatnonzero(np.isnan(line[:, 0]))
    pieces = np.split(line, pen)
    drawn = {tuple(np.round(np.r_[a, b], 12)) for p in pieces for a, b in zip(p[~np.isnan(p[:, 0])][:-1],
                                                                          p[~np.isnan(p[:, 0])][1:])}
    assert drawn == {tuple(np.round(np.r_[a, b], 12)) for a, b in segs}


def test_report_has_every_figure(pocket_report):
    res, data, path = pocket_report
    text = path.read_text()
    for s in SECTIONS:
        assert f"<h2>{s}</h2>" in text, s
    at = [text.index(f"<h2>{s}</h2>") for s in SECTIONS]
    assert at == sorted(at)          # in the page's order, whatever order they were drawn in
    assert text.count("<img ") == 6            # tool path, joints, speed, psi, time, part
    assert text.count("data:image/png;base64,") == 6
    assert "src=\"http" not in text and "<link" not in text     # self-contained
    # three.js and its controls inline, behind an import map, with the licence beside them
    assert text.count("data:text/javascript;base64,") == 2 and '<script type="importmap">' in text
    assert (ROOT / "orthoglide_cam" / "report" / "assets" / "LICENSE-three.txt").read_text().count("MIT") >= 1
    assert "RAPID_INTO_STOCK" in text                           # the findings table, with its line
    assert "<td>11</td>" in text
    json.dumps(data)                                            # JSON-serialisable as it stands


def test_time_accounting_adds_up_to_the_cycle_time(pocket_report):
    """The seconds per cause and per line (JSON ``time_accounting``) each sum to the cycle time;
    every line that moves has a time, and a line's time lost against F is within its time."""
    res, data, _ = pocket_report
    acc = data["time_accounting"]
    T = res.plan.cycle_time_s
    assert sum(acc["by_cause_s"].values()) == pytest.approx(T, rel=1e-9)
    pl = acc["per_line"]
    assert sum(pl["time_s"]) == pytest.approx(T, rel=1e-9)
    # the lines executed, sampled independently of the accounting
    t = np.linspace(0.0, T, 200_001)
    assert set(pl["line"]) == set(np.unique(res.plan.line_of(t)).tolist())
    assert rep.time_per_line(res.plan) == dict(zip(pl["line"], pl["time_s"]))
    assert all(0 <= lost <= t + 1e-12 for t, lost in zip(pl["time_s"], pl["lost_vs_feed_s"]))
    assert acc["resolution_s"] <= 1e-3 and len(acc["causes"]) == 12      # F, v, a, j of 3 joints, 2 more


@pytest.mark.parametrize("jerk_limited", [False, True])
def test_a_joint_acceleration_bound_program_is_charged_to_that_joint(jerk_limited):
    """80 mm moves back and forth along x at 1000 mm/s, which the first leg drives: rho1's
    acceleration is the cause that dominates, 100 % of the cycle under TOPP-RA and 58 % on the
    stream that ships (its jerk, the S-curves' ramps, 36 %); no other joint's limit takes time;
    the cycle time adds up either way."""
    from motions import moves
    from orthoglide_cam.machine import Machine
    from orthoglide_cam.report import view3d
    from orthoglide_cam.timing import jerk, plan
    m = Machine.default()
    pts = [[-40.0, 0, 0]] + [[40.0 if k % 2 else -40.0, 0.0, 0.0] for k in range(1, 9)]
    mo = moves(pts, feed=1000.0, path_mode=0)
    p = plan.plan(mo, m)
    if jerk_limited:
        p = jerk.plan(mo, m, unlimited=p)
    acc = view3d.time_accounting(p)
    by = acc["by_cause_s"]
    T = p.cycle_time_s
    assert sum(by.values()) == pytest.approx(T, rel=1e-9)
    assert max(by, key=by.get) == "rho1 acceleration" and by["rho1 acceleration"] > 0.5 * T
    others = [c for c in by if c.startswith(("rho2", "rho3")) or c == "feed F" or c == "rho1 velocity"]
    assert all(by[c] == 0 for c in others), {c: by[c] for c in others}
    if jerk_limited:
        assert by["rho1 acceleration"] + by["rho1 jerk"] > 0.9 * T
    else:
        assert by["rho1 acceleration"] > 0.95 * T
        assert all(acc["causes"][c] == "rho1 acceleration" for c in acc["per_line"]["cause"])


def test_the_accounting_says_near_which_face_a_cause_takes_its_time():
    """The same moves 10 mm from the cube's -Y face (machine frame) are rho1's acceleration near
    the -Y face, and the HTML's lead sentence says so; at the cube's centre no face is named."""
    from motions import moves
    from orthoglide_cam.machine import Machine
    from orthoglide_cam.report import view3d
    from orthoglide_cam.timing import plan
    m = Machine.default()
    for y, face in ((-90.0, "-Y"), (0.0, None)):
        pts = [[-20.0, y, 0]] + [[20.0 if k % 2 else -20.0, y, 0.0] for k in range(1, 9)]
        acc = view3d.time_accounting(plan.plan(moves(pts, feed=1000.0, path_mode=0), m))
        assert acc["near_face"].get("rho1 acceleration") == face
        lead = view3d.cause_table(acc).split("</b>")[0]
        assert "of the cycle is rho1 acceleration" in lead and (f"near the cube's {face} face" in lead) == (face is not None)


def test_time_per_line_adds_up(pocket_report):
    res, _, _ = pocket_report
    per_line = rep.time_per_line(res.plan)
    assert sum(per_line.values()) == pytest.approx(res.plan.cycle_time_s, rel=1e-6)
    assert all(v > 0 for v in per_line.values())


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed")
def test_report_renders_in_chromium(pocket_report, tmp_path):
    _, _, path = pocket_report
    shot = tmp_path / "shot.png"
    subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                    "--no-first-run", "--disable-background-networking", "--disable-component-update",
                    "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1400,6000",
                    f"--screenshot={shot}", path.as_uri()], capture_output=True, timeout=120)
    assert shot.exists() and shot.stat().st_size > 50_000
    import matplotlib.image as mpimg
    img = mpimg.imread(shot)
    assert img.shape[0] == 6000 and img.shape[1] == 1400
    # the page is not blank: plenty of non-white pixels, and some coloured ones (plots)
    rgb = img[..., :3]
    assert np.mean(rgb.sum(axis=2) < 2.9) > 0.02
    assert np.mean(rgb.std(axis=2) > 0.1) > 0.002


def test_run_job_gives_what_the_command_prints_and_writes(tmp_path):
    """A library caller gets the command's summary, its JSON document and its report files from
    ``run_job`` alone; the command's own files and text are the same."""
    from orthoglide_cam.cli import main
    from click.testing import CliRunner
    part = tmp_path / "engrave.nc"
    shutil.copy(ROOT / "samples" / "engrave.nc", part)
    shutil.copy(ROOT / "samples" / "engrave.camotics.json", tmp_path / "engrave.camotics.json")
    lib = tmp_path / "lib"
    res = run_job(part, JobOptions(out_dir=str(lib), json_path=str(tmp_path / "lib.json"),
                                   html_path=str(tmp_path / "lib.html"), stl=str(tmp_path / "lib.stl")))
    assert res.ok and res.report is not None and res.summary.startswith(f"{part}: OK")
    written = json.loads((tmp_path / "lib.json").read_text())
    assert written == json.loads(json.dumps(res.report))
    assert written["outputs"] == {"setpoints": str(lib / "engrave.nc.setpoints.csv"),
                                  "stl": str(tmp_path / "lib.stl"), "report": str(tmp_path / "lib.html"),
                                  "json": str(tmp_path / "lib.json")}
    html = (tmp_path / "lib.html").read_text()
    assert "<h2>Summary</h2>" in html or "Summary" in html
    assert (tmp_path / "lib.stl").stat().st_size > 0 and (lib / "engrave.nc.setpoints.csv").exists()
    # the command: the same verdict, summary lines and JSON (but for where the files went and timings)
    cmd = tmp_path / "cmd"
    r = CliRunner().invoke(main, [str(part), "-o", str(cmd), "--json", str(tmp_path / "cmd.json")])
    assert r.exit_code == 0, r.output
    def text(summary):      # but for the lines naming the output files, which differ
        return [ln for ln in summary.splitlines()
                if not ln.lstrip().startswith(("setpoints:", "json:", "report:", "stl:"))]
    assert text(r.output) == text(res.summary) and "findings: 0 error(s)" in res.summary
    by_cmd = json.loads((tmp_path / "cmd.json").read_text())
    for d in (by_cmd, written):
        for k in ("outputs", "timings_s", "peak_rss_mb"):
            d.pop(k)
    assert by_cmd == written


def test_the_3d_view_draws_the_machine_files_fixture(tmp_path):
    """A fixture box in the machine file is in the view's scene, with the stock and the cube."""
    from orthoglide_cam.machine import Machine
    from orthoglide_cam.report import view3d
    m = Machine.from_dict({"stock": {"fixture_box_mm": [-30.0, -30.0, -40.0, 30.0, 30.0, -12.0]}})
    res = run_job(ROOT / "samples" / "drill-canned.nc", JobOptions(machine=m, write_setpoints=False, simulate=False))
    sc = view3d.scene(res, res.report)
    assert sc["fixture"] == [[-30.0, -30.0, -40.0], [30.0, 30.0, -12.0]]
    assert sc["stock"] is not None and sc["cube"] is not None and sc["path"]["n"] > 100


def _grow(ctx, mb):
    import numpy as np
    a = np.ones(int(mb * 2 ** 20 / 8))       # touched: resident
    return float(a[-1]) + ctx["shared"][0]


def test_the_forked_workers_peak_memory_is_kept():
    """``processes.forked_peak_mb``: the forked workers' largest peak resident set, the pages they
    share with this process (150 MB they only read) included: a worker that allocates 80 MB more
    peaks at about 230 MB; reset, nothing; one item runs here, no worker."""
    from orthoglide_cam import processes
    shared = np.ones(150 * 2 ** 20 // 8)
    here = processes.peak_rss_mb()
    processes.forked_peak_mb(reset=True)
    out = list(processes.forked_map(_grow, {"shared": shared}, [80, 20, 10], 2))
    assert out == [2.0, 2.0, 2.0]
    peak = processes.forked_peak_mb(reset=True)
    assert 150 + 70 < peak < here + 130, (peak, here)
    assert processes.forked_peak_mb() == 0.0
    list(processes.forked_map(_grow, {"shared": shared}, [5], 1))
    assert processes.forked_peak_mb() == 0.0


def test_a_jobs_forked_planning_workers_are_in_its_peak_memory():
    """A stream whose candidate shares are planned in forked workers (samples/engrave.nc: a short
    stream on two cores) reports their largest peak, in the JSON as the command's -v prints it."""
    from orthoglide_cam.processes import cores
    if cores() < 2:
        pytest.skip("one core: no planning workers")
    res = run_job(ROOT / "samples" / "engrave.nc", JobOptions(simulate=False, write_setpoints=False))
    data = rep.build_json(res)
    assert data["peak_rss_mb"]["forked_workers"] > 20      # numpy alone takes more


def _where_run(ctx, item):
    import os
    return os.getpid(), item


def test_here_first_plans_the_first_item_here_while_the_workers_plan_the_rest():
    """``forked_map(here_first=True)``: the results in order, the first from this process, the
    others from forked workers (forked before it starts: the cores have three items for two)."""
    import os
    from orthoglide_cam import processes
    out = list(processes.forked_map(_where_run, None, [0, 1, 2], 2, here_first=True))
    assert [i for _, i in out] == [0, 1, 2]
    assert out[0][0] == os.getpid() and all(pid != os.getpid() for pid, _ in out[1:])
    assert all(pid != os.getpid() for pid, _ in processes.forked_map(_where_run, None, [0, 1, 2], 2))
