"""Rerun end to end: recordings equal the JSON traces, live streams reach a real receiver, and a
missing or vanishing viewer never holds up a job."""

from __future__ import annotations

import csv
import json
import os
import signal
import sqlite3
import subprocess
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
from rerun.experimental import RrdReader

from conftest import Receiver, Server, free_port, recording_name, static_values

SERIES = {
    "/joint/phi": "phi",
    "/joint/phi_d": "phi_d",
    "/joint/error": "e",
    "/actuator/delta_mm": "delta",
    "/control/u_eq": "u_eq",
    "/control/s": "s",
    "/disturbance/tau_d": "tau_d",
}


def _seconds(col: pa.Array) -> np.ndarray:
    """A `sim_time` column (duration) as float seconds."""
    if pa.types.is_duration(col.type):
        unit = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}[col.type.unit]
        return col.cast(pa.int64()).to_numpy(zero_copy_only=False) * unit
    return np.asarray(col.to_numpy(zero_copy_only=False), dtype=float)


def read_series(
    path: Path, recording_id: str | None = None, series: dict[str, str] = SERIES,
    timeline: str = "sim_time",
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The scalar series named in `series` of one recording in an .rrd file: entity -> (t, value),
    sorted by t, the time on `timeline` (seconds, or a sequence's numbers)."""
    reader = RrdReader(path)
    store = None
    if recording_id is not None:
        matches = [r for r in reader.recordings() if r.recording_id == recording_id]
        assert matches, f"no recording {recording_id} in {path}: {reader.recordings()}"
        store = matches[0]
    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for chunk in reader.stream(store=store):
        ent = chunk.entity_path
        if ent not in series or chunk.is_static:
            continue
        rb = chunk.to_record_batch()
        names = rb.schema.names
        tcol = next(n for n in names if n.endswith(timeline) or n == timeline)
        vcol = next(n for n in names if n.lower().endswith("scalars"))
        t = _seconds(rb.column(tcol))
        v = np.array([x[0] for x in rb.column(vcol).to_pylist()], dtype=float)
        parts.setdefault(ent, []).append((t, v))
    out = {}
    for ent, ps in parts.items():
        t = np.concatenate([p[0] for p in ps])
        v = np.concatenate([p[1] for p in ps])
        order = np.argsort(t, kind="stable")
        out[ent] = (t[order], v[order])
    return out


# The recording shows these in other units than the trace: factor from the trace's.
SCALE = {"/actuator/delta_mm": 1e3}


def assert_series_equal_trace(series: dict, trace: dict) -> None:
    assert set(series) == set(SERIES), f"series in the recording: {sorted(series)}"
    t_ref = np.asarray(trace["t"], dtype=float)
    for ent, col in SERIES.items():
        t, v = series[ent]
        assert len(t) == len(t_ref), f"{ent}: {len(t)} samples, the trace has {len(t_ref)}"
        # sim_time is stored in nanoseconds.
        np.testing.assert_allclose(t, t_ref, rtol=0, atol=1e-9, err_msg=ent)
        expected = np.asarray(trace[col], dtype=float)
        if ent in SCALE:
            expected = expected * SCALE[ent]
        np.testing.assert_array_equal(v, expected, err_msg=ent)


def test_recording_equals_the_json_trace(tmp_path, procs):
    server = Server(tmp_path / "data", "--workers", "1")
    procs.append(server)
    job = server.submit({"duration_s": 1.0, "name": "recorded",
                         "disturbances": [{"kind": "sinusoid", "amplitude_nm": 0.2, "frequency_hz": 3}]})
    v = server.wait(job)
    assert v["status"] == "succeeded"
    assert "viewer" not in v["result"], "no live viewer configured"
    code, raw = server.request("GET", f"/v1/jobs/{job}/recording.rrd")
    assert code == 200
    rrd = tmp_path / "job.rrd"
    rrd.write_bytes(raw)
    _, trace = server.json("GET", f"/v1/jobs/{job}/trace")
    assert_series_equal_trace(read_series(rrd), trace)
    reader = RrdReader(rrd)
    [entry] = reader.recordings()
    assert entry.recording_id == job
    assert entry.application_id == "seasim"
    assert reader.blueprints(), "a blueprint lays out the views"
    entities = {c.entity_path for c in reader.stream()}
    assert {"/leg/pelvis", "/leg/pelvis/points", "/leg/thigh", "/leg/joints", "/leg/actuator",
            "/leg/target", "/scenario"} <= entities


def test_three_jobs_at_once_reach_a_headless_receiver(tmp_path, procs):
    recv = Receiver(free_port(), tmp_path / "recv.rrd")
    procs.append(recv)
    server = Server(tmp_path / "data", "--workers", "3", "--rerun-url", recv.url)
    procs.append(server)
    # Longer than the metrics transient (1 s), so that the result has window metrics to compare.
    jobs = [server.submit({"duration_s": 1.25 + 0.25 * i, "name": f"live {i}"}) for i in range(3)]
    views = [server.wait(j) for j in jobs]
    for v in views:
        assert v["status"] == "succeeded"
        viewer = v["result"]["viewer"]
        assert viewer["delivered"] is True, viewer
        assert viewer["samples_dropped"] == 0, viewer
        assert viewer["samples_sent"] == len(server.json("GET", f"/v1/jobs/{v['id']}/trace")[1]["t"])
    recv.stop()
    assert recv.proc.returncode is not None
    reader = RrdReader(recv.save)
    ids = {r.recording_id for r in reader.recordings()}
    stores = {r.recording_id: r for r in reader.recordings()}
    for i, (j, v) in enumerate(zip(jobs, views)):
        assert j in ids, f"recording {j} missing from {ids}"
        _, trace = server.json("GET", f"/v1/jobs/{j}/trace")
        assert_series_equal_trace(read_series(recv.save, j), trace)
        # The live recording ends with the job's result.
        assert recording_name(recv.save, stores[j]) == f"live {i}"
        result = static_values(recv.save, "/__properties/result", stores[j])
        assert result["status"] == "succeeded"
        assert result["rms_error_rad"] == v["result"]["metrics"]["rms_error_rad"]


def _baseline_wall(server: Server) -> float:
    v = server.wait(server.submit({"duration_s": 3.0}))
    assert v["status"] == "succeeded"
    return v["wall_s"]


def test_nobody_listening_does_not_hold_up_a_job(tmp_path, procs):
    port = free_port()  # nothing listens here
    server = Server(tmp_path / "data", "--workers", "1", "--rerun-url", f"rerun+http://127.0.0.1:{port}/proxy")
    procs.append(server)
    t0 = time.time()
    v = server.wait(server.submit({"duration_s": 3.0}))
    took = time.time() - t0
    assert v["status"] == "succeeded"
    viewer = v["result"]["viewer"]
    assert viewer["delivered"] is False
    assert viewer["samples_dropped"] > 0, viewer
    assert took < 15, f"took {took:.1f} s"
    code, raw = server.request("GET", "/metrics")
    dropped = [l for l in raw.decode().splitlines() if l.startswith("seasim_telemetry_dropped_total ")]
    assert dropped and int(float(dropped[0].split()[1])) >= viewer["samples_dropped"]


def test_a_receiver_that_stops_mid_job_does_not_fail_it(tmp_path, procs):
    recv = Receiver(free_port(), tmp_path / "recv.rrd")
    procs.append(recv)
    server = Server(tmp_path / "data", "--workers", "1", "--rerun-url", recv.url)
    procs.append(server)
    job = server.submit({"duration_s": 40.0, "solver": {"kind": "rk4"}})
    deadline = time.time() + 30
    while True:
        _, v = server.json("GET", f"/v1/jobs/{job}")
        if v["status"] == "running" and v["progress"] > 0.1:
            break
        assert v["status"] in ("queued", "running") and time.time() < deadline, v
        time.sleep(0.01)
    # The receiver dies in the middle of the job: the server is stopped (SIGSTOP) while its
    # database says the job runs, so the job cannot end before the receiver is gone.
    db = sqlite3.connect(f"file:{tmp_path / 'data' / 'seasim.db'}?mode=ro", uri=True, timeout=1)
    while True:
        os.kill(server.proc.pid, signal.SIGSTOP)
        time.sleep(0.05)
        try:
            (status,) = db.execute("SELECT status FROM jobs WHERE id = ?", (job,)).fetchone()
        except sqlite3.OperationalError:
            status = None
        if status == "running":
            break
        assert status in (None, "queued"), status
        os.kill(server.proc.pid, signal.SIGCONT)
    db.close()
    recv.proc.kill()
    recv.proc.wait()
    os.kill(server.proc.pid, signal.SIGCONT)
    v = server.wait(job)
    assert v["status"] == "succeeded"
    viewer = v["result"]["viewer"]
    assert viewer["delivered"] is False
    assert viewer["samples_dropped"] > 0, viewer
    # Normal time: the same job without a viewer takes about as long (generous bound for CI noise).
    alone = Server(tmp_path / "data2", "--workers", "1")
    procs.append(alone)
    base = alone.wait(alone.submit({"duration_s": 40.0, "solver": {"kind": "rk4"}}))["wall_s"]
    assert v["wall_s"] < 2.0 * base + 3.0, f"{v['wall_s']} s vs {base} s without a viewer"


MOTOR_SERIES = {"/motor/v_in": "v_in_v", "/motor/current": "current_a"}


def test_a_run_on_the_electromechanical_plant_records_voltage_and_current(tmp_path):
    """`seasim run --rrd --trace` on the electromechanical plant: the recording has the motor's
    two series, equal to the trace's two extra columns; a reduced-plant run has neither."""
    cli = Path(os.environ["SEASIM_SERVER_BIN"]).with_name("seasim")
    scenario = tmp_path / "em.json"
    scenario.write_text('{"gains": {"set": "digital"}, "duration_s": 0.3, '
                        '"plant": {"kind": "electromechanical", "motor": {"v_max": 24}}}')
    rrd, trace = tmp_path / "em.rrd", tmp_path / "em.csv"
    subprocess.run([cli, "run", scenario, "--rrd", rrd, "--trace", trace], check=True,
                   capture_output=True, timeout=120)
    with trace.open() as f:
        rows = list(csv.DictReader(f))
    series = read_series(rrd, series=MOTOR_SERIES)
    assert set(series) == set(MOTOR_SERIES), sorted(series)
    for ent, col in MOTOR_SERIES.items():
        t, v = series[ent]
        np.testing.assert_allclose(t, [float(r["t"]) for r in rows], rtol=0, atol=1e-9)
        np.testing.assert_array_equal(v, [float(r[col]) for r in rows], err_msg=ent)
    assert np.max(np.abs(series["/motor/v_in"][1])) <= 24.0
    reduced = tmp_path / "reduced.rrd"
    subprocess.run([cli, "run", "--rrd", reduced], check=True, capture_output=True, timeout=120)
    assert read_series(reduced, series=MOTOR_SERIES) == {}


def test_a_servers_recording_of_an_electromechanical_job_has_voltage_and_current(tmp_path, procs):
    """The recording a server renders from its stored trace: the motor's two series equal the
    trace's `v_in_v` and `current_a` columns."""
    server = Server(tmp_path / "data", "--workers", "1")
    procs.append(server)
    job = server.submit({"gains": {"set": "digital"}, "duration_s": 0.3,
                         "plant": {"kind": "electromechanical", "motor": {"v_max": 24}}})
    assert server.wait(job)["status"] == "succeeded"
    _, trace = server.json("GET", f"/v1/jobs/{job}/trace")
    code, raw = server.request("GET", f"/v1/jobs/{job}/recording.rrd")
    assert code == 200
    path = tmp_path / "job.rrd"
    path.write_bytes(raw)
    series = read_series(path, series=MOTOR_SERIES)
    assert set(series) == set(MOTOR_SERIES), sorted(series)
    for ent, col in MOTOR_SERIES.items():
        t, v = series[ent]
        np.testing.assert_allclose(t, trace["t"], rtol=0, atol=1e-9)
        np.testing.assert_array_equal(v, trace[col], err_msg=ent)
    assert np.max(np.abs(series["/motor/v_in"][1])) <= 24.0


def _design_series(parameters: int) -> dict[str, str]:
    out = {e: e for e in ("/objective/feasible", "/objective/infeasible", "/objective/best",
                          "/violation")}
    out.update({f"/parameters/{i}": f"/parameters/{i}" for i in range(parameters)})
    return out


def test_a_design_search_in_rerun(tmp_path, procs):
    """A server's design search recording: each parameter and each objective against the
    evaluations equal the search's history, the best-so-far line ends at the best candidate's
    objective, and `seasim design --rrd` records the same search with the same series."""
    body = {
        "name": "rerun check",
        "base": {"duration_s": 1.0, "metrics": {"transient_s": 0.3}, "gains": {"set": "digital"}},
        "parameters": [{"path": "gains.c", "range": [3, 300], "log": True},
                       {"path": "gains.k2", "range": [3, 3000], "log": True}],
        "constraints": ["peak_abs_u_eq_m_s2 <= 2000"],
        "budget": {"evaluations": 13},
        "optimizer": {"kind": "cma-es", "seed": 2},
    }
    server = Server(tmp_path / "data", "--workers", "2")
    procs.append(server)
    code, v = server.json("POST", "/v1/designs", body)
    assert code == 202, v
    deadline = time.time() + 120
    while True:
        code, view = server.json("GET", v["links"]["self"])
        assert code == 200, view
        if view["status"] != "running":
            break
        assert time.time() < deadline, view
        time.sleep(0.05)
    assert view["status"] == "succeeded", view
    code, raw = server.request("GET", v["links"]["recording"])
    assert code == 200
    path = tmp_path / "design.rrd"
    path.write_bytes(raw)
    assert "design rerun check" in recording_name(path)
    wanted = _design_series(2)
    series = read_series(path, series=wanted, timeline="evaluation")
    history = view["history"]
    n = len(history)
    assert n == 13
    for i in range(2):
        k, x = series[f"/parameters/{i}"]
        np.testing.assert_array_equal(k, np.arange(n))
        np.testing.assert_array_equal(x, [h["values"][i] for h in history])
    k, best = series["/objective/best"]
    np.testing.assert_array_equal(k, np.arange(n))
    assert best[-1] == view["best"]["objective"]
    assert np.all(np.diff(best) <= 0), best
    feasible = [j for j, h in enumerate(history) if h["feasible"] and h["objective"] is not None]
    k, o = series["/objective/feasible"]
    np.testing.assert_array_equal(k, feasible)
    np.testing.assert_array_equal(o, [history[j]["objective"] for j in feasible])

    cli = Path(os.environ["SEASIM_SERVER_BIN"]).with_name("seasim")
    spec = tmp_path / "design.json"
    spec.write_text(json.dumps(body))
    local = tmp_path / "local.rrd"
    subprocess.run([cli, "design", spec, "--rrd", local], check=True, capture_output=True,
                   timeout=300)
    mine = read_series(local, series=wanted, timeline="evaluation")
    assert set(mine) == set(series)
    for ent in series:
        for a, b in zip(mine[ent], series[ent]):
            np.testing.assert_array_equal(a, b, err_msg=ent)
