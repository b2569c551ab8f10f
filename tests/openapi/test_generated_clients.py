"""Python clients generated from the OpenAPI document a server serves, used as a new user would:
openapi-generator's `python` generator (PyPI `openapi-generator-cli`, which runs its jar with the
machine's java) and openapi-python-client. For each, the document is fetched from a running
server, a client is generated from it and imported, and with that client a job is submitted,
waited for and its result and trace read, then a sweep with both kinds of axis (`values` and
`range`) is submitted and waited for.

Run by `.ci/run` from a venv that holds both generators, pinned, and the generated clients'
runtime dependencies (so nothing is fetched here): `SEASIM_OPENAPI_GENERATOR` is the path of the
`openapi-generator-cli` executable and `SEASIM_OPENAPI_PYTHON_CLIENT` that of
`openapi-python-client`; a test whose variable is unset is skipped."""

from __future__ import annotations

import importlib
import json
import math
import os
import re
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from openapi_server import served

# A short run whose metrics window is not empty (the default transient is 1 s).
DURATION_S = 0.3
TRANSIENT_S = 0.1
# The sweep: one axis of values, one of a range: 2 x 3 points.
SWEEP_VALUES = [5.0, 10.0]
SWEEP_RANGE = (1.0, 2.0, 3)
TIMEOUT_S = 120.0


def tool(variable: str) -> Path:
    found = os.environ.get(variable)
    if not found:
        pytest.skip(f"{variable} is not set (.ci/run sets it to the generator in its venv)")
    return Path(found)


def run(cmd: list[str], cwd: Path, exe: Path) -> str:
    """Run a generator with its venv's scripts first on the PATH (openapi-python-client runs
    `ruff` from there); its output is returned and, on failure, shown."""
    env = {**os.environ, "PATH": f"{exe.parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    p = subprocess.run(
        cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=600, check=False
    )
    out = p.stdout + p.stderr
    assert p.returncode == 0, f"{cmd[0]} failed ({p.returncode}):\n{out}"
    return out


def import_fresh(package: str, parent: Path) -> Any:
    sys.path.insert(0, str(parent))
    try:
        for name in [m for m in sys.modules if m == package or m.startswith(package + ".")]:
            del sys.modules[name]
        return importlib.import_module(package)
    finally:
        sys.path.remove(str(parent))


def wait(what: str, poll: Callable[[], Any], done: Callable[[Any], bool]) -> Any:
    deadline = time.monotonic() + TIMEOUT_S
    while True:
        v = poll()
        if done(v):
            return v
        assert time.monotonic() < deadline, f"{what} did not end within {TIMEOUT_S} s: {v}"
        time.sleep(0.2)


def value(e: Any) -> str:
    """An enum member's string (both generators make string enums)."""
    return e.value if hasattr(e, "value") else str(e)


def assert_number(x: Any, what: str) -> None:
    assert isinstance(x, (int, float)) and not isinstance(x, bool), f"{what} = {x!r}"
    assert math.isfinite(x), f"{what} = {x!r}"


def check_trace(body: bytes) -> int:
    """The trace's columns, each as long as `t`; returns the row count."""
    trace = json.loads(body)
    rows = len(trace["t"])
    assert rows > 0, trace
    for column in ("phi", "phi_d"):
        assert len(trace[column]) == rows, (column, rows)
    assert trace["t"][-1] == pytest.approx(DURATION_S), trace["t"][-1]
    return rows


def check_metrics(m: Any, what: str) -> None:
    assert_number(m.max_abs_error_rad, f"{what}.max_abs_error_rad")
    assert_number(m.rms_error_rad, f"{what}.rms_error_rad")
    assert_number(m.window_s, f"{what}.window_s")
    assert m.window_s == pytest.approx(DURATION_S - TRANSIENT_S), m.window_s
    assert isinstance(m.steps, int) and m.steps > 0, m.steps


def check_sweep(view: Any) -> None:
    points = len(SWEEP_VALUES) * SWEEP_RANGE[2]
    assert view.points == points, view
    assert view.done == points, view
    assert list(view.axes) == ["gains.c", "gains.k1"], view.axes
    assert len(view.rows) == points, view.rows
    start, stop, num = SWEEP_RANGE
    grid = {(c, start + k * (stop - start) / (num - 1)) for c in SWEEP_VALUES for k in range(num)}
    # Each row's axis values (a mapping in both clients).
    seen = {(row.values["gains.c"], row.values["gains.k1"]) for row in view.rows}
    assert seen == grid, seen
    for row in view.rows:
        assert value(row.status) == "succeeded", row
        check_metrics(row.metrics, f"row {row.index}")


def use_openapi_generator(exe: Path, url: str, doc: Path, tmp_path: Path) -> None:
    out = tmp_path / "oag"
    log = run(
        [
            str(exe), "generate", "-g", "python", "-i", str(doc), "-o", str(out),
            "--additional-properties", "packageName=seasim_oag",
        ],
        tmp_path,
        exe,
    )
    assert " ERROR " not in log, log
    oag = import_fresh("seasim_oag", out)
    from seasim_oag.api.jobs_api import JobsApi  # type: ignore[import-not-found]
    from seasim_oag.api.sweeps_api import SweepsApi  # type: ignore[import-not-found]
    from seasim_oag.models import (  # type: ignore[import-not-found]
        Axis, MetricsSpec, Range, RangeAxis, ScenarioSpec, SweepSpec, ValuesAxis,
    )

    with oag.ApiClient(oag.Configuration(host=url)) as client:
        jobs, sweeps = JobsApi(client), SweepsApi(client)
        scenario = ScenarioSpec(
            name="openapi-generator", duration_s=DURATION_S,
            metrics=MetricsSpec(transient_s=TRANSIENT_S),
        )
        accepted = jobs.submit_job(scenario)
        assert value(accepted.status) == "queued", accepted
        view = wait(
            "the job", lambda: jobs.get_job(accepted.id),
            lambda v: value(v.status) not in ("queued", "running"),
        )
        assert value(view.status) == "succeeded", view
        assert view.name == "openapi-generator"
        assert value(view.result.status) == "succeeded", view.result
        assert view.result.end_time_s == pytest.approx(DURATION_S)
        check_metrics(view.result.metrics, "result.metrics")
        # The trace's answer has no schema (its columns depend on the plant): read as JSON.
        trace = jobs.get_trace_without_preload_content(accepted.id)
        assert trace.status == 200, trace.status
        rows = check_trace(trace.read())
        print(f"openapi-generator: job {accepted.id} succeeded, trace of {rows} rows")

        spec = SweepSpec(
            base={"duration_s": DURATION_S, "metrics": {"transient_s": TRANSIENT_S}},
            axes=[
                Axis(ValuesAxis(path="gains.c", values=SWEEP_VALUES)),
                Axis(RangeAxis(
                    path="gains.k1",
                    range=Range(start=SWEEP_RANGE[0], stop=SWEEP_RANGE[1], num=SWEEP_RANGE[2]),
                )),
            ],
        )
        sweep = sweeps.submit_sweep(spec)
        assert sweep.points == len(SWEEP_VALUES) * SWEEP_RANGE[2], sweep
        view = wait(
            "the sweep", lambda: sweeps.get_sweep(sweep.id), lambda v: v.done == v.points
        )
        check_sweep(view)
        print(f"openapi-generator: sweep {sweep.id} of {view.points} points succeeded")


def use_openapi_python_client(exe: Path, url: str, doc: Path, tmp_path: Path) -> None:
    config = tmp_path / "config.json"
    config.write_text(json.dumps({"package_name_override": "seasim_opc"}))
    log = run(
        [
            str(exe), "generate", "--path", str(doc), "--config", str(config),
            "--meta", "none", "--output-path", str(tmp_path / "opc" / "seasim_opc"),
        ],
        tmp_path,
        exe,
    )
    # Every schema and every operation is generated. The one answer left out is the
    # OpenMetrics text of `GET /metrics`, a content type the generator does not read.
    warned = re.findall(r"WARNING parsing (\S+ \S+)", log)
    assert set(warned) <= {"GET /metrics"}, log
    assert "Unable to process schema" not in log, log
    import_fresh("seasim_opc", tmp_path / "opc")
    from seasim_opc import Client  # type: ignore[import-not-found]
    from seasim_opc.api.jobs import get_job, get_trace, submit_job  # type: ignore[import-not-found]
    from seasim_opc.api.sweeps import get_sweep, submit_sweep  # type: ignore[import-not-found]
    from seasim_opc.models import (  # type: ignore[import-not-found]
        JobAccepted, JobView, MetricsSpec, Range, RangeAxis, ScenarioSpec, SweepAccepted,
        SweepSpec, SweepSpecBase, SweepView, ValuesAxis,
    )

    with Client(base_url=url, raise_on_unexpected_status=True) as client:
        scenario = ScenarioSpec(
            name="openapi-python-client", duration_s=DURATION_S,
            metrics=MetricsSpec(transient_s=TRANSIENT_S),
        )
        accepted = submit_job.sync(client=client, body=scenario)
        assert isinstance(accepted, JobAccepted), accepted
        assert value(accepted.status) == "queued", accepted
        view = wait(
            "the job", lambda: get_job.sync(accepted.id, client=client),
            lambda v: value(v.status) not in ("queued", "running"),
        )
        assert isinstance(view, JobView), view
        assert value(view.status) == "succeeded", view
        assert view.name == "openapi-python-client"
        assert value(view.result.status) == "succeeded", view.result
        assert view.result.end_time_s == pytest.approx(DURATION_S)
        check_metrics(view.result.metrics, "result.metrics")
        # The trace's answer has no schema (its columns depend on the plant): read as JSON.
        trace = get_trace.sync_detailed(accepted.id, client=client)
        assert trace.status_code == 200, trace.status_code
        rows = check_trace(trace.content)
        print(f"openapi-python-client: job {accepted.id} succeeded, trace of {rows} rows")

        spec = SweepSpec(
            base=SweepSpecBase.from_dict(
                {"duration_s": DURATION_S, "metrics": {"transient_s": TRANSIENT_S}}
            ),
            axes=[
                ValuesAxis(path="gains.c", values=SWEEP_VALUES),
                RangeAxis(
                    path="gains.k1",
                    range_=Range(start=SWEEP_RANGE[0], stop=SWEEP_RANGE[1], num=SWEEP_RANGE[2]),
                ),
            ],
        )
        sweep = submit_sweep.sync(client=client, body=spec)
        assert isinstance(sweep, SweepAccepted), sweep
        assert sweep.points == len(SWEEP_VALUES) * SWEEP_RANGE[2], sweep
        view = wait(
            "the sweep", lambda: get_sweep.sync(sweep.id, client=client),
            lambda v: v.done == v.points,
        )
        assert isinstance(view, SweepView), view
        check_sweep(view)
        print(f"openapi-python-client: sweep {sweep.id} of {view.points} points succeeded")


# Each generator: the variable naming its executable, and how its client is generated and used.
GENERATORS = {
    "openapi-generator": ("SEASIM_OPENAPI_GENERATOR", use_openapi_generator),
    "openapi-python-client": ("SEASIM_OPENAPI_PYTHON_CLIENT", use_openapi_python_client),
}


@pytest.mark.parametrize("generator", GENERATORS)
def test_a_generated_client_submits_waits_and_reads(tmp_path: Path, generator: str) -> None:
    variable, use = GENERATORS[generator]
    exe = tool(variable)
    # A server and its OpenAPI document, written to the file the generator reads.
    with served(tmp_path, "--workers", "2") as (server, doc):
        path = tmp_path / "openapi.json"
        path.write_text(json.dumps(doc))
        use(exe, server.url, path, tmp_path)
