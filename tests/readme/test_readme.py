"""Every shell and Python block of the README runs, as a user would run it, against a live server.

A fenced block whose info string is `sh` or `python` runs unless the line before it is a comment
`<!-- not run: REASON -->` (a block that starts a server for good, needs Docker, or is this
test's own command). What the harness does for the user:

- a shell block runs in bash (`-e`) in a scratch directory that holds the repository's
  `examples/`, `clients/` and `docker/`, with `SEASIM_URL` naming a live server (two workers,
  its own data directory) and the built binaries first on `PATH`;
- `cargo run --release -p NAME -- ARGS` runs as `NAME ARGS` (and `cargo run --release -p NAME` as
  `NAME`): the binary `cargo test --workspace`
  built (the README's commands build it themselves; here it is built already);
- a Python block and the `python` of a shell block are the README venv's
  (`SEASIM_README_VENV`, which `.ci/run` makes with the README's own `pip install` line): the
  install line is checked that way, not by downloading here.

Without `SEASIM_README_VENV` the Python blocks are skipped with a note (under CI they must run).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "support"))
from seasim_process import ServerProcess, server_bin  # noqa: E402

SKIP = re.compile(r"<!--\s*not run:\s*(.+?)\s*-->")
CARGO_RUN = re.compile(r"cargo run --release -p ([\w-]+)(?: --(?= |$)|(?=\s|$))", re.M)


def blocks() -> list[tuple[int, str, str, str | None]]:
    """(line, language, text, reason not run) of every sh and python block of the README."""
    lines = (ROOT / "README.md").read_text().splitlines()
    out = []
    i = 0
    while i < len(lines):
        m = re.fullmatch(r"```(\w*)\s*", lines[i])
        if not m:
            i += 1
            continue
        start, lang = i, m.group(1)
        j = i + 1
        while not lines[j].startswith("```"):
            j += 1
        if lang in ("sh", "python"):
            prev = next((lines[k] for k in range(start - 1, -1, -1) if lines[k].strip()), "")
            skip = SKIP.search(prev)
            out.append((start + 1, lang, "\n".join(lines[start + 1 : j]) + "\n", skip and skip.group(1)))
        i = j + 1
    return out


BLOCKS = blocks()


def test_the_readme_has_blocks_that_run():
    """The harness finds the README's blocks (a parser that found none would pass everything)."""
    run = [b for b in BLOCKS if b[3] is None]
    assert len([b for b in run if b[1] == "sh"]) >= 3, BLOCKS
    assert [b for b in run if b[1] == "python"], BLOCKS


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory):
    s = ServerProcess(tmp_path_factory.mktemp("readme-server") / "data", "--workers", "2")
    yield s
    s.stop()


def readme_python() -> Path | None:
    venv = os.environ.get("SEASIM_README_VENV")
    if venv:
        return Path(venv) / "bin" / "python"
    if os.environ.get("CI") in ("1", "true"):
        raise RuntimeError("CI must set SEASIM_README_VENV (see .ci/run)")
    return None


@pytest.fixture
def scratch(tmp_path: Path) -> Path:
    for name in ("examples", "clients", "docker"):
        (tmp_path / name).symlink_to(ROOT / name)
    return tmp_path


@pytest.mark.parametrize(
    "line,lang,text,reason", BLOCKS, ids=[f"README.md:{b[0]}:{b[1]}" for b in BLOCKS]
)
def test_block(line: int, lang: str, text: str, reason: str | None, server, scratch: Path):
    if reason:
        pytest.skip(f"README.md:{line} is not run: {reason}")
    python = readme_python()
    bins = server_bin().parent
    path = [str(bins)]
    if python is not None:
        path.insert(0, str(python.parent))
    env = {
        **os.environ,
        "SEASIM_URL": server.url,
        "PATH": os.pathsep.join([*path, os.environ.get("PATH", "")]),
    }
    env.pop("SEASIM_TOKEN", None)
    if lang == "python":
        if python is None:
            pytest.skip(f"README.md:{line}: set SEASIM_README_VENV to run the Python blocks")
        cmd = [str(python), "-c", text]
    else:
        if python is None and re.search(r"^\s*(python|pip)\b", text, re.M):
            pytest.skip(f"README.md:{line}: set SEASIM_README_VENV to run its Python commands")
        cmd = ["bash", "-e", "-c", CARGO_RUN.sub(r"\1", text)]
    res = subprocess.run(cmd, cwd=scratch, env=env, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, (
        f"README.md:{line} ({lang}) exited {res.returncode}\n--- block\n{text}"
        f"--- stdout\n{res.stdout[-4000:]}\n--- stderr\n{res.stderr[-4000:]}"
    )
