"""Fixtures: a seasim-server process on a loopback port 0 (the binary `cargo test --workspace`
built, or `SEASIM_SERVER_BIN`), stopped at the end of each test."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "tests" / "support"))
from seasim_process import ServerProcess, server  # noqa: E402, F401


@pytest.fixture
def token_server(tmp_path: Path) -> Iterator[ServerProcess]:
    s = ServerProcess(tmp_path / "data", "--workers", "1", "--token", "s3cret-token")
    yield s
    s.stop()
