"""What the tests in this folder share: a seasim-server process (`tests/support/seasim_process.py`)
and the OpenAPI document it serves."""

from __future__ import annotations

import json
import sys
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "support"))
from seasim_process import ServerProcess  # noqa: E402

__all__ = ["ServerProcess", "served"]


@contextmanager
def served(tmp_path: Path, *args: str) -> Iterator[tuple[ServerProcess, Any]]:
    """A server started with `args`, its data under `tmp_path`, and the OpenAPI document it serves
    (fetched from `/openapi.json` and parsed); the server stops when the block is left."""
    server = ServerProcess(tmp_path / "data", *args)
    try:
        with urllib.request.urlopen(f"{server.url}/openapi.json", timeout=10) as r:
            doc = json.load(r)
        yield server, doc
    finally:
        server.stop()
