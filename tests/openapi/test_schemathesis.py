"""The OpenAPI document against the server that serves it: the document validates as OpenAPI
(openapi-spec-validator), its schema of a sweep admits exactly the axes the server takes (a
fixed set of cases, validated with jsonschema and posted), and `schemathesis run` with every
check finds nothing (no 5xx, no
schema-valid request refused, no undocumented status, every answer as documented), configured
by `schemathesis.toml` beside this file. Run by `.ci/run` from a venv with both pinned; the
schemathesis command is `SEASIM_SCHEMATHESIS` or `schemathesis` on the PATH."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from openapi_server import ServerProcess, served

HERE = Path(__file__).resolve().parent


def schemathesis() -> str:
    found = os.environ.get("SEASIM_SCHEMATHESIS") or shutil.which("schemathesis")
    if not found:
        pytest.skip("schemathesis is not installed (.ci/run installs it)")
    return found


def test_the_document_is_valid_openapi(tmp_path: Path) -> None:
    validator = pytest.importorskip("openapi_spec_validator")
    with served(tmp_path, "--workers", "1") as (_, doc):
        assert doc["openapi"].startswith("3.1")
        validator.validate(doc)


# Sweep axes, each on its own in a sweep over a short base scenario: whether the schema admits
# it must be whether the server takes it. `null` stands for a field left out.
RANGE = {"start": 1, "stop": 2, "num": 2}
AXES = [
    {"path": "gains.c", "values": [5, 10]},
    {"path": "gains.c", "range": RANGE},
    {"path": "gains.c", "values": None, "range": RANGE},
    {"path": "gains.c", "values": [5], "range": None},
    {"path": "gains.c"},
    {"path": "gains.c", "values": [5], "range": RANGE},
    {"path": "gains.c", "values": None, "range": None},
    {"path": "gains.c", "values": []},
    {"path": ""},
    {"path": "", "values": [5]},
    {"path": "", "range": RANGE},
    {"path": "gains.c", "values": [5], "extra": 1},
]


def test_the_sweep_schema_admits_the_axes_the_server_takes(tmp_path: Path) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    with served(tmp_path, "--workers", "1") as (server, doc):
        schema = {"$ref": "#/components/schemas/SweepSpec", "components": doc["components"]}
        validator = jsonschema.Draft202012Validator(schema)
        seen = []
        for axis in AXES:
            body = {"base": {"duration_s": 0.1}, "axes": [axis]}
            admitted = validator.is_valid(body)
            req = urllib.request.Request(
                f"{server.url}/v1/sweeps", data=json.dumps(body).encode(),
                headers={"Content-Type": "application/json"}, method="POST",
            )
            try:
                with urllib.request.urlopen(req, timeout=30) as r:
                    status = r.status
            except urllib.error.HTTPError as e:
                status = e.code
            assert status in (202, 400, 422), (axis, status)
            seen.append((axis, admitted, status))
    disagree = [(a, admitted, status) for a, admitted, status in seen if admitted != (status == 202)]
    assert not disagree, f"schema and server disagree (axis, admitted, status): {disagree}"
    assert sum(admitted for _, admitted, _ in seen) == 4, seen


def test_the_server_answers_as_its_openapi_document_says(tmp_path: Path) -> None:
    st = schemathesis()
    # Short runs and a deep queue: the fuzzer's accepted jobs and sweeps finish quickly and none
    # is turned away for room, so every answer it sees is about the request itself.
    server = ServerProcess(
        tmp_path / "data",
        "--workers", "1",
        "--max-duration-s", "2",
        "--max-wall-s", "10",
        "--queue-size", "1000000",
    )
    # Every check is on by default. `--checks all` is not passed: with it on the command line the
    # stateful phase ran `use_after_free` on a job's GET after its cancel, which
    # `schemathesis.toml` switches off for those operations (the cancelled job stays, as the API
    # says); without it those settings hold.
    try:
        run = subprocess.run(
            [
                st, "--config-file", str(HERE / "schemathesis.toml"),
                "run", f"{server.url}/openapi.json",
                "--workers", "1",
                "--no-color",
                "--report", "junit",
                "--report-dir", str(tmp_path / "report"),
            ],
            cwd=tmp_path,
            timeout=1800,
        )
    finally:
        server.stop()
    assert run.returncode == 0, "schemathesis found failures (above)"
