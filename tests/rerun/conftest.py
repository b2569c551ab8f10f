"""Fixtures for the Rerun end-to-end tests: the seasim-server binary, the wheel's `rerun` binary,
free loopback ports, and processes that are always cleaned up."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
from rerun.experimental import RrdReader

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "support"))
from seasim_process import ServerProcess, stop_process  # noqa: E402


def rerun_bin() -> Path:
    """The wheel's native `rerun` binary. The `rerun` script on PATH is a Python launcher that runs
    it as a child process: signals sent to the launcher would not reach the receiver."""
    import rerun

    native = Path(rerun.__file__).resolve().parent.parent / "rerun_cli" / "rerun"
    if native.exists():
        return native
    found = shutil.which("rerun", path=str(Path(sys.executable).parent))
    if not found:
        raise RuntimeError("the rerun-sdk wheel's `rerun` binary was not found")
    return Path(found)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port: int, timeout: float = 30.0) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port}")


def static_values(path: Path, entity: str, store=None) -> dict:
    """Every component of `entity`'s static chunks in one store of `path`: name -> value."""
    out = {}
    for chunk in RrdReader(path).stream(store=store):
        if chunk.entity_path != entity or not chunk.is_static:
            continue
        rb = chunk.to_record_batch()
        for name in rb.schema.names:
            if not name.startswith("rerun."):
                out[name] = rb.column(name).to_pylist()[-1][0]
    return out


def recording_name(path: Path, store=None) -> str:
    return static_values(path, "/__properties", store)["RecordingInfo:name"]


class Server(ServerProcess):
    """A seasim-server process with JSON helpers."""

    def request(self, method: str, path: str, body: bytes | None = None) -> tuple[int, bytes]:
        req = urllib.request.Request(self.url + path, data=body, method=method)
        req.add_header("content-type", "application/json")
        try:
            with urllib.request.urlopen(req, timeout=30) as r:
                return r.status, r.read()
        except urllib.error.HTTPError as e:
            return e.code, e.read()

    def json(self, method: str, path: str, body: object | None = None) -> tuple[int, object]:
        data = None if body is None else json.dumps(body).encode()
        code, raw = self.request(method, path, data)
        return code, json.loads(raw) if raw else None

    def submit(self, scenario: dict) -> str:
        code, v = self.json("POST", "/v1/jobs", scenario)
        assert code == 202, v
        return v["id"]

    def wait(self, job_id: str, timeout: float = 120.0) -> dict:
        deadline = time.time() + timeout
        while time.time() < deadline:
            code, v = self.json("GET", f"/v1/jobs/{job_id}")
            assert code == 200, v
            if v["status"] not in ("queued", "running"):
                return v
            time.sleep(0.02)
        raise TimeoutError(f"job {job_id} did not end")


class Receiver:
    """The wheel's `rerun` binary, headless, receiving on a loopback port and saving to a file."""

    def __init__(self, port: int, save: Path) -> None:
        self.port = port
        self.save = save
        self.proc = subprocess.Popen(
            [str(rerun_bin()), "--bind", "127.0.0.1", "--port", str(port), "--save", str(save)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        wait_port(port)

    @property
    def url(self) -> str:
        return f"rerun+http://127.0.0.1:{self.port}/proxy"

    def stop(self) -> None:
        stop_process(self.proc, timeout=30)


@pytest.fixture
def procs():
    """Everything started through this list is stopped at the end of the test."""
    started: list = []
    yield started
    for p in reversed(started):
        p.stop()
