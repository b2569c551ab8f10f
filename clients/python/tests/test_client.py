"""The Python client against a live seasim-server."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import uuid
from pathlib import Path

import httpx
import pandas as pd
import pytest

import seasim

SHORT = {"duration_s": 0.5, "name": "short", "metrics": {"transient_s": 0.1}}
HERE = Path(__file__).resolve().parent


def test_submit_wait_and_trace(server):
    with seasim.Client(server.url) as client:
        job = client.submit(SHORT)
        assert uuid.UUID(job.id)
        end = job.wait(timeout=120)
        # The job JSON at its end, as GET /v1/jobs/{id} returns it.
        assert end == httpx.get(f"{server.url}/v1/jobs/{job.id}").json()
        assert end["status"] == "succeeded"
        metrics = end["result"]["metrics"]
        trace = job.trace()
        assert isinstance(trace, pd.DataFrame)
        assert list(trace.columns) == [
            "t", "phi_d", "phi", "e", "dphi", "delta", "ddelta", "u_eq", "s", "tau_d",
        ]
        assert trace["t"].iloc[0] == 0.0
        assert math.isclose(trace["t"].iloc[-1], 0.5, abs_tol=1e-9)
        # The trace's largest |e| is the metric's (samples between steps are interpolated).
        max_e = trace["e"].abs().max()
        assert metrics["max_abs_error_rad"] * 0.99 <= max_e <= metrics["max_abs_error_rad"] * (1 + 1e-6)
        assert ((trace["e"] - (trace["phi_d"] - trace["phi"])).abs() < 1e-12).all()
        assert [j["id"] for j in client.jobs(status="succeeded")] == [job.id]


def test_trace_without_pandas_is_a_dict_of_lists(server, monkeypatch):
    with seasim.Client(server.url) as client:
        job = client.submit(SHORT)
        job.wait(timeout=120)
        monkeypatch.setitem(sys.modules, "pandas", None)  # `import pandas` now fails
        trace = job.trace()
        assert isinstance(trace, dict)
        assert set(trace) >= {"t", "phi", "e"} and len(trace["t"]) == len(trace["e"]) > 100
        sweep = client.sweep({"base": {"duration_s": 0.2}, "axes": [{"path": "gains.k1", "values": [1, 2]}]})
        sweep.wait(timeout=120)
        rows = sweep.table()
        assert isinstance(rows, list) and [r["gains.k1"] for r in rows] == [1.0, 2.0]


def test_stream_ends_with_final(server):
    with seasim.Client(server.url) as client:
        # RK4: a job that is still running when the stream opens (the default solver ends a 1 s
        # run in milliseconds, before the first sample could be streamed).
        job = client.submit({"duration_s": 1.0, "solver": {"kind": "rk4"}})
        msgs = list(job.stream(rate_hz=20))
        assert msgs[0]["type"] == "state"
        assert msgs[-1]["type"] == "final" and msgs[-1]["status"] == "succeeded"
        samples = [m for m in msgs if m["type"] == "sample"]
        assert samples, [m["type"] for m in msgs]
        assert all(set(m) >= {"t", "phi", "phi_d", "e"} for m in samples)
        ts = [m["t"] for m in samples]
        assert ts == sorted(ts)
        metrics = msgs[-1]["result"]["metrics"]
        assert metrics == job.wait()["result"]["metrics"]


def test_cancel(server):
    with seasim.Client(server.url) as client:
        job = client.submit({"duration_s": 600, "solver": {"kind": "rk4"}})
        assert job.cancel()["status"] in ("cancelled", "cancelling")
        assert job.wait(timeout=60)["status"] == "cancelled"
        with pytest.raises(seasim.Refused) as e:
            job.cancel()
        assert e.value.status == 409 and e.value.error == "conflict"


def test_wait_times_out(server):
    with seasim.Client(server.url) as client:
        job = client.submit({"duration_s": 600, "solver": {"kind": "rk4"}})
        with pytest.raises(TimeoutError):
            job.wait(timeout=0.3)
        job.cancel()


def test_errors_carry_the_servers_field_and_message(server):
    with seasim.Client(server.url) as client:
        with pytest.raises(seasim.Refused) as e:
            client.submit({"gains": {"c": -1}})
        assert e.value.status == 422
        assert e.value.field == "gains.c"
        assert e.value.message.startswith("must be in")
        with pytest.raises(seasim.Refused) as e:
            client.submit({"gains": {"bogus": 1}})
        assert e.value.status == 400 and e.value.field and e.value.field.startswith("gains")
        with pytest.raises(seasim.Refused) as e:
            client.sweep({"axes": []})
        assert e.value.field == "axes"
        with pytest.raises(seasim.Refused) as e:
            client.job(str(uuid.uuid4())).info()
        assert e.value.status == 404 and e.value.error == "not_found"
        with pytest.raises(seasim.Refused) as e:
            list(client.job(str(uuid.uuid4())).stream())
        assert e.value.status == 404
        with pytest.raises(seasim.Refused) as e:
            client.jobs(limit=5000)
        assert e.value.field == "limit"


def test_unreachable():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with seasim.Client(f"http://127.0.0.1:{port}") as client:
        with pytest.raises(seasim.Unreachable):
            client.submit(SHORT)
        with pytest.raises(seasim.Unreachable):
            list(client.job(str(uuid.uuid4())).stream())


def test_token_and_environment_defaults(token_server, monkeypatch):
    monkeypatch.delenv("SEASIM_TOKEN", raising=False)
    monkeypatch.setenv("SEASIM_URL", token_server.url)
    with seasim.Client() as client:
        assert client.url == token_server.url
        with pytest.raises(seasim.Unauthorized) as e:
            client.submit(SHORT)
        assert e.value.status == 401
    with seasim.Client(token="wrong") as client, pytest.raises(seasim.Unauthorized):
        client.jobs()
    monkeypatch.setenv("SEASIM_TOKEN", "s3cret-token")
    with seasim.Client() as client:
        job = client.submit(SHORT)
        assert [m["type"] for m in job.stream()][-1] == "final"
        assert job.wait()["status"] == "succeeded"
    with seasim.Client(token="wrong") as client, pytest.raises(seasim.Unauthorized):
        list(client.job(job.id).stream())


def test_sweep_table(server, tmp_path):
    with seasim.Client(server.url) as client:
        spec = {
            "base": {"duration_s": 0.3, "metrics": {"transient_s": 0.1}},
            "axes": [{"path": "gains.k1", "values": [0.5, 2]}, {"path": "gains.k2", "values": [5, 20]}],
        }
        sweep = client.sweep(spec)
        assert (sweep.points, sweep.unique_points) == (4, 4)
        end = sweep.wait(timeout=120)
        assert end["done"] == 4
        counts = sweep.progress()
        assert counts["rows"] == [] and counts["by_status"] == end["by_status"] == {"succeeded": 4}
        assert (counts["points"], counts["done"], counts["progress"]) == (4, 4, 1.0)
        table = sweep.table(sort="rms_error_rad")
        assert isinstance(table, pd.DataFrame)
        assert list(table.columns[:5]) == ["index", "gains.k1", "gains.k2", "status", "job_id"]
        assert set(seasim.METRIC_KEYS) <= set(table.columns)
        assert table["rms_error_rad"].is_monotonic_increasing
        assert (table["status"] == "succeeded").all()
        served = {r["index"]: r["metrics"]["rms_error_rad"] for r in end["rows"]}
        assert {int(i): v for i, v in zip(table["index"], table["rms_error_rad"])} == served
        # The metric keys this client knows are the server's.
        # (A reduced-plant run has every metric but the motor's.)
        assert set(end["rows"][0]["metrics"]) == set(seasim.METRIC_KEYS) - seasim.MOTOR_METRIC_KEYS
        # Its Rerun recording (read back in tests/rerun): an .rrd file, smaller without the points.
        every = sweep.recording(tmp_path / "sweep.rrd")
        none = sweep.recording(tmp_path / "sweep-only.rrd", points=[])
        assert every.read_bytes()[:4] == none.read_bytes()[:4] == b"RRF2"
        assert every.stat().st_size > none.stat().st_size
        with pytest.raises(seasim.Refused) as bad:
            sweep.recording(tmp_path / "x.rrd", points=[4])
        assert bad.value.field == "points"
        job = client.job(end["rows"][0]["job_id"])
        assert job.recording(tmp_path / "job.rrd").read_bytes()[:4] == b"RRF2"


def test_margin_search(server):
    # The digital gain set at 1 kHz, with a torque step after the transient.
    scenario = {
        "duration_s": 2.0,
        "gains": {"set": "digital"},
        "sampling": {"period_s": 1e-3},
        "disturbances": [{"kind": "step", "torque_nm": 1.0, "start_s": 1.2}],
    }
    with seasim.Client(server.url) as client:
        margin = client.margin(scenario, 0, 0.02, rel_tol=0.1, name="step")
        end = margin.wait(timeout=300)
        assert end["status"] == "succeeded", end
        lo, hi = end["bracket"]
        assert end["margin"] == lo and lo > 0 and (hi is None or lo < hi <= lo * 1.1)
        runs = end["runs"]
        assert runs[0]["scale"] == 0 and runs[0]["passed"]
        # Each verdict is its job's: ran to the end within the tolerance.
        for r in runs:
            job = client.job(r["job_id"]).info()
            err = job["result"]["metrics"]["max_abs_error_after_transient_rad"]
            assert err == r["max_abs_error_after_transient_rad"]
            assert r["passed"] == (job["status"] == "succeeded" and err <= 0.02)
        with pytest.raises(seasim.Refused) as e:
            client.margin(scenario, 3, 0.02)
        assert e.value.field == "criterion.disturbance"


def test_design_search(server, tmp_path):
    spec = {
        "name": "digital gains",
        "base": {"duration_s": 1.0, "metrics": {"transient_s": 0.3}, "gains": {"set": "digital"}},
        "parameters": [{"path": "gains.c", "range": [3, 300], "log": True}],
        "cases": [{"name": "nominal"}, {"name": "heavy", "overlay": {"plant": {"m": 3.0}}}],
        "constraints": ["peak_abs_u_eq_m_s2 <= 2000"],
        "budget": {"evaluations": 10},
    }
    with seasim.Client(server.url) as client:
        design = client.design(spec)
        assert design.budget == 10 and design.cases == ["nominal", "heavy"]
        end = design.wait(timeout=300)
        assert end["status"] == "succeeded", end
        assert end["evaluations"] == 10 and end["stopped"] == "budget"
        best = end["best"]
        assert best["feasible"] and best["values"]["gains.c"] == end["history"][best["index"]]["values"][0]
        feasible = [h["objective"] for h in end["history"] if h["feasible"]]
        assert best["objective"] == min(feasible)
        # Each case of an evaluation is a job holding that case's result.
        for case, job_id in zip(best["cases"], end["history"][best["index"]]["job_ids"]):
            assert client.job(job_id).info()["result"]["metrics"] == case["metrics"]
        # The best design runs as a job, to the nominal case's metrics.
        job = design.best_job().wait()
        assert job["result"]["metrics"] == best["cases"][0]["metrics"]
        rrd = design.recording(tmp_path / "design.rrd")
        assert rrd.read_bytes()[:4] == b"RRF2", rrd.read_bytes()[:8]
        with pytest.raises(seasim.Refused) as e:
            client.design({**spec, "constraints": ["speed <= 1"]})
        assert e.value.field == "constraints[0]"


@pytest.mark.parametrize("script", ["paper.py", "heatmap.py"])
def test_examples_write_their_png(server, tmp_path, script):
    out = tmp_path / script.replace(".py", ".png")
    env = {**os.environ, "SEASIM_URL": server.url, "MPLBACKEND": "Agg"}
    args = [sys.executable, str(HERE.parent / "examples" / script), "--out", str(out)]
    if script == "heatmap.py":
        args += ["--duration-s", "0.3", "--points", "3"]
    done = subprocess.run(args, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert out.stat().st_size > 10_000
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Keep a copy where CI prints it, to be looked at.
    keep = os.environ.get("SEASIM_PNG_DIR")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        (Path(keep) / out.name).write_bytes(out.read_bytes())
        print(f"wrote {Path(keep) / out.name}")


def test_a_sweep_table_lists_points_that_did_not_succeed_last(server):
    """The controller periods of 20 and 50 ms diverge within milliseconds: whatever the order,
    their rows come last and carry no error figure."""
    with seasim.Client(server.url) as client:
        sweep = client.sweep({"base": {"duration_s": 2, "gains": {"set": "digital"}},
                              "axes": [{"path": "sampling.period_s", "values": [0.02, 0.001, 0.05, 0.003]}]})
        sweep.wait(timeout=120)
        for sort in ("max_abs_error_after_transient_rad", "rms_error_rad"):
            for order in ("asc", "desc"):
                table = sweep.table(sort=sort, order=order)
                rows = table.to_dict("records") if hasattr(table, "to_dict") else table
                assert [r["status"] for r in rows] == ["succeeded"] * 2 + ["diverged"] * 2, rows
                figures = [r[sort] for r in rows[:2]]
                assert figures == sorted(figures, reverse=order == "desc"), figures
                for r in rows[2:]:
                    assert r[sort] is None or r[sort] != r[sort], r  # None, or NaN in a DataFrame
