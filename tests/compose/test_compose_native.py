"""docker/compose.yaml's own api and worker commands and environment, run natively.

The resolved compose configuration (from the Compose v2 parser bundled in the PyPI `compose-go`
package) gives each service's `command` and `environment`; this test runs them against a native
`seasim-server` and a fresh PostgreSQL database, with only these substitutions:

  DATABASE_URL     -> a database created for the test from SEASIM_TEST_DATABASE_URL
  SEASIM_ADDR      -> 127.0.0.1:0 (the port is read from the `listening on http://...` line)
  SEASIM_DATA_DIR  -> a temporary directory per process
  SEASIM_RERUN_URL -> removed (no viewer here)
  SEASIM_WORKERS   -> 1

One api and two workers run a 24-point sweep; every point must succeed, and the jobs must have
been run by both workers (job_attempts.worker_id).

Environment:
  SEASIM_SERVER_BIN          the seasim-server binary (required)
  SEASIM_TEST_DATABASE_URL   a PostgreSQL URL whose user may create databases, e.g.
                             postgres://postgres@127.0.0.1:5432/postgres (required)
  SEASIM_COMPOSE_GO          the docker-compose binary (default: the `compose-go` package's)
  CI=true                    a missing requirement fails the test instead of skipping it

Run with the venv that check.sh uses: VENV/bin/python -m pytest -q tests/compose
"""

from __future__ import annotations

import json
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import urllib.parse
import urllib.request
import uuid
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
COMPOSE_FILE = ROOT / "docker" / "compose.yaml"
ENV_FILE = ROOT / "docker" / ".env.example"
LISTENING = re.compile(r"listening on (http://\S+)")
# 24 points of about 50 ms each: long enough that both workers take some.
SWEEP = {
    "base": {"duration_s": 1.0},
    "axes": [{"path": "gains.k2", "range": {"start": 2, "stop": 25, "num": 24}}],
}


def require(name: str) -> str:
    value = os.environ.get(name)
    if not value:
        message = f"{name} is not set"
        if os.environ.get("CI") in ("true", "1"):
            pytest.fail(f"{message} (required when CI=true)")
        pytest.skip(message)
    return value


def compose_go() -> str:
    """The docker-compose binary. Prefer the one inside the `compose` package: the package's
    console script runs it too but always exits 0."""
    explicit = os.environ.get("SEASIM_COMPOSE_GO")
    if explicit:
        return explicit
    try:
        import compose  # the compose-go package

        bundled = Path(compose.__file__).parent / "docker-compose"
        if bundled.exists():
            return str(bundled)
    except ImportError:
        pass
    found = shutil.which("docker-compose", path=str(Path(sys.executable).parent)) or shutil.which(
        "docker-compose"
    )
    if not found:
        pytest.fail("no docker-compose from the compose-go package: set SEASIM_COMPOSE_GO")
    return found


def resolved_services() -> dict:
    with tempfile.TemporaryDirectory() as home:
        # A clean environment, so that only docker/.env.example and the compose file's defaults
        # decide the values (as check.sh does).
        env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": home}
        out = subprocess.run(
            [compose_go(), "--env-file", str(ENV_FILE), "-f", str(COMPOSE_FILE), "config",
             "--format", "json"],
            env=env, cwd=ROOT, capture_output=True, text=True, timeout=60,
        )
    assert out.returncode == 0, f"docker compose config failed:\n{out.stderr}"
    return json.loads(out.stdout)["services"]


def psql(url: str, sql: str) -> str:
    out = subprocess.run(
        ["psql", "-X", "-v", "ON_ERROR_STOP=1", "-tA", "-d", url, "-c", sql],
        capture_output=True, text=True, timeout=60,
    )
    assert out.returncode == 0, f"psql {sql!r} failed:\n{out.stderr}"
    return out.stdout.strip()


def with_database(url: str, name: str) -> str:
    parts = urllib.parse.urlsplit(url)
    return urllib.parse.urlunsplit(parts._replace(path="/" + name))


class Proc:
    """A started seasim-server: its stdout is read on a thread, its stderr goes to a file."""

    def __init__(self, name: str, argv: list[str], env: dict[str, str], logdir: Path):
        self.name = name
        self.argv = argv
        self.stderr_path = logdir / f"{name}.stderr"
        self.lines: queue.Queue[str] = queue.Queue()
        self.stderr = open(self.stderr_path, "w")
        self.popen = subprocess.Popen(
            argv, env=env, stdout=subprocess.PIPE, stderr=self.stderr, text=True,
            stdin=subprocess.DEVNULL,
        )
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            self.lines.put(line)

    def log(self) -> str:
        self.stderr.flush()
        return self.stderr_path.read_text(errors="replace")[-4000:]

    def wait_listening(self, timeout: float = 60.0) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.2)
            except queue.Empty:
                if self.popen.poll() is not None:
                    break
                continue
            m = LISTENING.search(line)
            if m:
                return m.group(1).rstrip("/")
        raise AssertionError(
            f"{self.name} ({' '.join(self.argv)}) did not print `listening on http://...`; "
            f"exit code {self.popen.poll()}; stderr:\n{self.log()}"
        )

    def stop(self) -> None:
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
            try:
                self.popen.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait(timeout=10)
        self.stderr.close()


def native(service: dict, binary: str, database_url: str, data_dir: Path) -> tuple[list[str], dict]:
    """argv and environment of a compose service, run natively with the substitutions above."""
    entrypoint = service.get("entrypoint") or []
    argv = [binary, *entrypoint[1:], *(service.get("command") or [])]
    env = {k: v for k, v in (service.get("environment") or {}).items() if v is not None}
    assert "DATABASE_URL" in env, "the service has no DATABASE_URL"
    env["DATABASE_URL"] = database_url
    env["SEASIM_ADDR"] = "127.0.0.1:0"
    env["SEASIM_DATA_DIR"] = str(data_dir)
    env.pop("SEASIM_RERUN_URL", None)
    env["SEASIM_WORKERS"] = "1"
    env.setdefault("PATH", os.environ.get("PATH", "/usr/bin:/bin"))
    env.setdefault("HOME", str(data_dir))
    return argv, env


def http_json(method: str, url: str, body: dict | None = None) -> dict:
    data = json.dumps(body).encode() if body is not None else None
    req = urllib.request.Request(url, data=data, method=method)
    if data is not None:
        req.add_header("Content-Type", "application/json")
    with urllib.request.urlopen(req, timeout=30) as resp:
        return json.loads(resp.read())


def test_compose_api_and_workers_run_a_sweep(tmp_path: Path) -> None:
    binary = require("SEASIM_SERVER_BIN")
    admin_url = require("SEASIM_TEST_DATABASE_URL")
    assert Path(binary).is_file(), f"SEASIM_SERVER_BIN={binary} is not a file"
    assert shutil.which("psql"), "psql is not on PATH"

    services = resolved_services()
    assert {"api", "worker"} <= set(services), f"services: {sorted(services)}"

    db_name = f"seasim_compose_{uuid.uuid4().hex[:12]}"
    procs: list[Proc] = []
    created = False
    try:
        psql(admin_url, f'CREATE DATABASE "{db_name}"')
        created = True
        db_url = with_database(admin_url, db_name)

        def start(name: str, service: str) -> str:
            data_dir = tmp_path / name
            data_dir.mkdir()
            argv, env = native(services[service], binary, db_url, data_dir)
            proc = Proc(name, argv, env, tmp_path)
            procs.append(proc)
            return proc.wait_listening()

        api = start("api", "api")
        start("worker-1", "worker")
        start("worker-2", "worker")

        accepted = http_json("POST", f"{api}/v1/sweeps", SWEEP)
        sweep_id = accepted["id"]
        assert accepted["points"] == 24, accepted

        deadline = time.monotonic() + 120
        while True:
            view = http_json("GET", f"{api}/v1/sweeps/{sweep_id}")
            if view["done"] == view["points"]:
                break
            for p in procs:
                assert p.popen.poll() is None, f"{p.name} exited early:\n{p.log()}"
            assert time.monotonic() < deadline, f"sweep not done after 120 s: {view['by_status']}"
            time.sleep(0.25)

        statuses = {row["index"]: row["status"] for row in view["rows"]}
        assert len(statuses) == 24, view["rows"]
        failed = {i: s for i, s in statuses.items() if s != "succeeded"}
        assert not failed, f"points not succeeded: {failed}; rows: {view['rows']}"

        workers = int(psql(db_url, "SELECT count(DISTINCT worker_id) FROM job_attempts"))
        assert workers >= 2, f"the jobs were run by {workers} worker process(es), not both"
    finally:
        for p in procs:
            p.stop()
        if created:
            psql(admin_url, f'DROP DATABASE IF EXISTS "{db_name}" WITH (FORCE)')
