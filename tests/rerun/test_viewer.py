"""The Rerun view a user opens: recordings read back with RrdReader (names, properties, the
blueprint's views and ranges) and rendered in the real web viewer (`rerun --serve-web`, headless
Chromium with software WebGL2) at 1600 x 900, each screenshot written where the test prints it.
The screenshots in docs/rerun.md are these."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest
from rerun.experimental import RrdReader

from conftest import Server, recording_name, static_values
from viewer import WebViewer, chromium, shoot

# The series' colours (seasim_rerun::SERIES) and the sweep plots' line colours at both ends of
# their palette.
PHI = (31, 119, 180)
U_EQ = (148, 103, 189)
DELTA = (44, 160, 44)
SLIDING = (255, 127, 14)
TAU_D = (140, 86, 75)
FIRST_LINE = (68, 1, 84)
LAST_LINE = (253, 231, 37)


def shots_dir(tmp_path: Path) -> Path:
    d = Path(os.environ.get("SEASIM_SCREENSHOT_DIR") or tmp_path / "shots")
    d.mkdir(parents=True, exist_ok=True)
    return d


def have_chromium() -> bool:
    found = bool(shutil.which("chromium") and shutil.which("chromedriver"))
    if not found and os.environ.get("CI"):
        raise RuntimeError("CI runs the web viewer tests: chromium and chromedriver must be installed")
    return found


def in_the_web_viewer(rrd: Path, out: Path, colors: dict[str, tuple[int, int, int]],
                      left: float = 1.0) -> dict[str, int]:
    if not have_chromium():
        pytest.skip("the web viewer test needs chromium and chromedriver (.ci/run installs them)")
    viewer = WebViewer(rrd)
    driver = chromium(1600, 900)
    try:
        counts = shoot(driver, viewer.url, out, colors, left=left)
    finally:
        driver.quit()
        viewer.stop()
    print(f"\nscreenshot of {rrd.name} in the Rerun web viewer: {out} ({counts} pixels)")
    return counts


def blueprint_views(path: Path, store_index: int = 0) -> dict[str, dict]:
    """The blueprint's views by display name: their properties' components."""
    reader = RrdReader(path)
    bp = reader.blueprints()[store_index]
    views: dict[str, str] = {}
    props: dict[str, dict] = {}
    for chunk in reader.stream(store=bp):
        rb = chunk.to_record_batch()
        ent = chunk.entity_path
        for name in rb.schema.names:
            if name.endswith("display_name") and ent.startswith("/view/"):
                views[ent] = rb.column(name).to_pylist()[-1][0]
            elif not name.startswith("rerun.") and ent.startswith("/view/"):
                props.setdefault(ent.rsplit("/", 1)[0], {})[name] = rb.column(name).to_pylist()[-1]
    return {label: props.get(ent, {}) for ent, label in views.items()}


def test_the_paper_run_reads_at_a_glance(tmp_path):
    """`seasim run --rrd` of the paper's scenario: named from its gains, its properties the
    scenario's and the result's, views only of what it has, and every series drawn in the web
    viewer."""
    cli = Path(os.environ["SEASIM_SERVER_BIN"]).with_name("seasim")
    rrd = tmp_path / "paper.rrd"
    out = subprocess.run([cli, "run", "--rrd", rrd], check=True, capture_output=True, timeout=300)
    result = json.loads(out.stdout)
    [entry] = RrdReader(rrd).recordings()
    assert entry.application_id == "seasim"
    assert recording_name(rrd) == "seasim run (c 10, rho 3, k1 1, k2 5, lambda 1)"
    gains = static_values(rrd, "/__properties/gains")
    assert gains == {"c": 10.0, "rho": 3.0, "k1": 1.0, "k2": 5.0, "lambda": 1.0}
    scenario = static_values(rrd, "/__properties/scenario")
    assert scenario["disturbances"] == "none"
    assert scenario["duration_s"] == 6.0
    props = static_values(rrd, "/__properties/result")
    assert props["status"] == "succeeded"
    for k, v in result["metrics"].items():
        if v is not None:
            assert props[k] == v, k
    summary = static_values(rrd, "/scenario")["TextDocument:text"]
    assert "## Result: succeeded" in summary and "```json" in summary
    views = blueprint_views(rrd)
    assert "Disturbance tau_D (N m)" not in views, "no disturbance, no view"
    assert not any("Motor" in v for v in views)
    late = views["U_eq after the transient, t >= 1 s (m/s^2)"]
    assert late["VisibleTimeRanges:ranges"], late
    # -0.58 to 0.61 mm, rounded out to whole millimetres so that the viewer labels its ticks.
    assert views["Spring deflection Delta (mm)"]["ScalarAxis:range"] == [[-1.0, 1.0]]
    assert views["Joint angle phi, phi_d (rad)"]["PlotLegend:corner"] == [2]  # right top
    counts = in_the_web_viewer(rrd, shots_dir(tmp_path) / "rerun-paper-run.png",
                               {"phi": PHI, "u_eq": U_EQ, "delta": DELTA, "s": SLIDING})
    assert all(n > 150 for n in counts.values()), counts


def test_a_disturbed_server_job_shows_its_disturbance(tmp_path, procs):
    """A server job's recording under heel strikes and sway: its name, its result's properties
    as the job reports them, and the Disturbance view, drawn."""
    server = Server(tmp_path / "data", "--workers", "1")
    procs.append(server)
    job = server.submit({
        "name": "heel strikes and sway", "duration_s": 6.0,
        "disturbances": [
            {"kind": "periodic", "shape": "half_sine", "torque_nm": 0.5, "period_s": 1.2,
             "start_s": 0.5, "width_s": 0.08},
            {"kind": "sinusoid", "amplitude_nm": 0.2, "frequency_hz": 3}]})
    v = server.wait(job)
    assert v["status"] == "succeeded"
    code, raw = server.request("GET", f"/v1/jobs/{job}/recording.rrd")
    assert code == 200
    rrd = tmp_path / "job.rrd"
    rrd.write_bytes(raw)
    assert recording_name(rrd) == "heel strikes and sway"
    scenario = static_values(rrd, "/__properties/scenario")
    assert scenario["disturbances"].startswith("half-sine pulses 0.5 N m every 1.2 s"), scenario
    props = static_values(rrd, "/__properties/result")
    assert props["status"] == "succeeded"
    assert props["max_abs_error_after_transient_rad"] == v["result"]["metrics"]["max_abs_error_after_transient_rad"]
    views = blueprint_views(rrd)
    assert "Disturbance tau_D (N m)" in views
    in_the_web_viewer(rrd, shots_dir(tmp_path) / "rerun-disturbed-run.png",
                      {"phi": PHI, "tau_d": TAU_D, "delta": DELTA})


def test_a_sweep_in_rerun(tmp_path, procs):
    """`GET /v1/sweeps/{id}/recording.rrd`: a recording per point under the sweep's application,
    named and labelled with its axis values and holding its metrics, and a sweep recording with a
    line per value of the second axis and heat maps; the web viewer draws its lines."""
    server = Server(tmp_path / "data", "--workers", "2")
    procs.append(server)
    code, sweep = server.json("POST", "/v1/sweeps", {
        "name": "c by k2", "base": {"duration_s": 2.0},
        "axes": [{"path": "gains.c", "values": [5, 10, 20, 40]},
                 {"path": "gains.k2", "values": [1, 5, 25]}]})
    assert code == 202, sweep
    sid = sweep["id"]
    assert sweep["links"]["recording"] == f"/v1/sweeps/{sid}/recording.rrd"
    for _ in range(600):
        _, table = server.json("GET", f"/v1/sweeps/{sid}")
        if table["done"] == table["points"]:
            break
        time.sleep(0.1)
    assert table["by_status"] == {"succeeded": 12}, table["by_status"]
    code, raw = server.request("GET", sweep["links"]["recording"])
    assert code == 200
    rrd = tmp_path / "sweep.rrd"
    rrd.write_bytes(raw)
    recs = RrdReader(rrd).recordings()
    assert len(recs) == 13
    assert {r.application_id for r in recs} == {"seasim sweep c by k2"}
    by_id = {r.recording_id: r for r in recs}
    assert recording_name(rrd, by_id[sid]) == "sweep c by k2: metrics vs gains.c, gains.k2"
    for row in table["rows"]:
        store = by_id[f"{sid}-point-{row['index']}"]
        c, k2 = row["values"]["gains.c"], row["values"]["gains.k2"]
        assert recording_name(rrd, store) == f"#{row['index']} gains.c = {c:g}, gains.k2 = {k2:g}"
        assert static_values(rrd, "/__properties/sweep", store) == {"gains.c": c, "gains.k2": k2}
        assert static_values(rrd, "/__properties/gains", store)["c"] == c
        result = static_values(rrd, "/__properties/result", store)
        assert result["rms_error_rad"] == row["metrics"]["rms_error_rad"]
    entities = {c.entity_path for c in RrdReader(rrd).stream(store=by_id[sid])}
    assert {"/heatmap/max_abs_error_after_transient_rad", "/heatmap/rms_error_rad", "/summary"} <= entities
    assert {f"/metrics/rms_error_rad/{i}" for i in range(3)} <= entities
    code, raw = server.request("GET", f"/v1/sweeps/{sid}/recording.rrd?points=1,x")
    assert code == 400 and json.loads(raw)["field"] == "points"
    code, raw = server.request("GET", f"/v1/sweeps/{sid}/recording.rrd?points=12")
    assert code == 400 and "12 points" in json.loads(raw)["message"]
    code, raw = server.request("GET", f"/v1/sweeps/{sid}/recording.rrd?points=")
    assert code == 200
    only = tmp_path / "sweep-only.rrd"
    only.write_bytes(raw)
    assert [r.recording_id for r in RrdReader(only).recordings()] == [sid]
    # The plots' lines, in the left half (the heat maps, right, share the palette).
    in_the_web_viewer(only, shots_dir(tmp_path) / "rerun-sweep.png",
                      {"first": FIRST_LINE, "last": LAST_LINE}, left=0.5)
