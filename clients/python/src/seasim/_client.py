"""The client: HTTP through httpx, a job's live stream through websockets."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from ._metrics import METRIC_KEYS, MOTOR_METRIC_KEYS

DEFAULT_URL = "http://127.0.0.1:8080"

_ENDED = frozenset({"succeeded", "diverged", "failed", "cancelled"})


class SeasimError(Exception):
    """A call that did not get the answer it asked for.

    ``status`` is the HTTP status (``None`` when the server was not reached), ``error`` the
    server's error code, ``field`` the JSON path of the field at fault (or ``None``) and
    ``message`` what is wrong.
    """

    def __init__(
        self,
        message: str,
        *,
        status: int | None = None,
        error: str | None = None,
        field: str | None = None,
    ) -> None:
        super().__init__(f"{field}: {message}" if field else message)
        self.status = status
        self.error = error
        self.field = field
        self.message = message


class Refused(SeasimError):
    """The server refused the request (a 4xx other than 401): bad input, unknown id, conflict."""


class Unauthorized(SeasimError):
    """The token is missing or wrong (401)."""


class ServerError(SeasimError):
    """The server failed (5xx)."""


class Unreachable(SeasimError):
    """The server could not be reached."""


def _error(status: int, text: str) -> SeasimError:
    try:
        body = json.loads(text)
        error, field, message = body.get("error"), body.get("field"), body["message"]
    except (ValueError, KeyError, AttributeError, TypeError):
        error, field, message = None, None, text.strip() or f"HTTP {status}"
    kind: type[SeasimError]
    if status == 401:
        kind = Unauthorized
    elif 400 <= status < 500:
        kind = Refused
    else:
        kind = ServerError
    return kind(message, status=status, error=error, field=field or None)


class Client:
    """A client of one seasim server.

    ``url`` defaults to ``SEASIM_URL``, then ``http://127.0.0.1:8080``; ``token`` to
    ``SEASIM_TOKEN``. Use it as a context manager, or call :meth:`close`.
    """

    def __init__(
        self, url: str | None = None, token: str | None = None, timeout: float = 30.0
    ) -> None:
        self.url = (url or os.environ.get("SEASIM_URL") or DEFAULT_URL).rstrip("/")
        self.token = token if token is not None else os.environ.get("SEASIM_TOKEN") or None
        headers = {"authorization": f"Bearer {self.token}"} if self.token else {}
        self._http = httpx.Client(base_url=self.url, headers=headers, timeout=timeout)

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    def request(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        """Send a request; a non-2xx answer raises the matching :class:`SeasimError`."""
        try:
            r = self._http.request(method, path, **kwargs)
        except httpx.TransportError as e:
            raise Unreachable(f"cannot reach {self.url}{path}: {e}") from e
        if r.is_success:
            return r
        raise _error(r.status_code, r.text)

    def json(self, method: str, path: str, **kwargs: Any) -> dict[str, Any]:
        """Send a request; the JSON object it answers."""
        r = self.request(method, path, **kwargs)
        v = r.json()
        if not isinstance(v, dict):
            raise ServerError(f"{path}: expected a JSON object, got {r.text[:200]!r}", status=r.status_code)
        return v

    def submit(self, scenario: dict[str, Any]) -> Job:
        """Submit a scenario (a dict as the server's scenario JSON); the job is queued."""
        answer = self.json("POST", "/v1/jobs", json=scenario)
        return Job(self, answer["id"])

    def job(self, job_id: str) -> Job:
        """A handle on an existing job (nothing is asked of the server yet)."""
        return Job(self, job_id)

    def jobs(self, status: str | None = None, limit: int = 50) -> list[dict[str, Any]]:
        """The newest jobs, as the server lists them."""
        params: dict[str, Any] = {"limit": limit}
        if status is not None:
            params["status"] = status
        jobs: list[dict[str, Any]] = self.json("GET", "/v1/jobs", params=params)["jobs"]
        return jobs

    def sweep(self, spec: dict[str, Any]) -> Sweep:
        """Submit a sweep (``{"base": scenario, "axes": [...]}``); its points are queued."""
        answer = self.json("POST", "/v1/sweeps", json=spec)
        return Sweep(self, answer["id"], answer["points"], answer["unique_points"])

    def margin(
        self,
        scenario: dict[str, Any],
        disturbance: int,
        tolerance_rad: float,
        rel_tol: float | None = None,
        max_scale: float | None = None,
        name: str | None = None,
    ) -> Margin:
        """Start a robustness-margin search: the largest scale of ``scenario``'s disturbance
        number ``disturbance`` that still tracks within ``tolerance_rad`` after the transient.
        The server runs each step of the bisection as a job."""
        criterion: dict[str, Any] = {"disturbance": disturbance, "tolerance_rad": tolerance_rad}
        if rel_tol is not None:
            criterion["rel_tol"] = rel_tol
        if max_scale is not None:
            criterion["max_scale"] = max_scale
        body: dict[str, Any] = {"scenario": scenario, "criterion": criterion}
        if name is not None:
            body["name"] = name
        answer = self.json("POST", "/v1/margins", json=body)
        return Margin(self, answer["id"])

    def design(self, spec: dict[str, Any]) -> Design:
        """Start a design search (``{"base", "parameters", "cases", "objective", "constraints",
        "budget", "optimizer"}``, as ``seasim design`` takes it): the values of the parameters
        that minimise the objective over the cases under the constraints. The server runs each
        case of each candidate as a job."""
        answer = self.json("POST", "/v1/designs", json=spec)
        return Design(self, answer["id"], answer["budget"], answer["cases"])


def _wait(
    poll: Callable[[], dict[str, Any]],
    done: Callable[[dict[str, Any]], bool],
    timeout: float | None,
    what: str,
) -> dict[str, Any]:
    deadline = None if timeout is None else time.monotonic() + timeout
    pause = 0.05
    while True:
        v = poll()
        if done(v):
            return v
        if deadline is not None and time.monotonic() + pause > deadline:
            raise TimeoutError(f"{what} has not ended after {timeout} s")
        time.sleep(pause)
        pause = min(pause * 2, 0.5)


class Job:
    """A job on a server."""

    def __init__(self, client: Client, job_id: str) -> None:
        self.client = client
        self.id = job_id

    def __repr__(self) -> str:
        return f"Job({self.id!r})"

    def info(self) -> dict[str, Any]:
        """The job as ``GET /v1/jobs/{id}`` returns it now."""
        return self.client.json("GET", f"/v1/jobs/{self.id}")

    def wait(self, timeout: float | None = None) -> dict[str, Any]:
        """Wait for the job's end; the job JSON at its end. ``TimeoutError`` after ``timeout`` s."""
        return _wait(self.info, lambda v: v["status"] in _ENDED, timeout, f"job {self.id}")

    def cancel(self) -> dict[str, Any]:
        """Cancel it (``{"id", "status": "cancelled" | "cancelling"}``)."""
        return self.client.json("DELETE", f"/v1/jobs/{self.id}")

    def trace(self) -> Any:
        """The telemetry: a pandas DataFrame with the trace's columns (``t``, ``phi_d``, ``phi``,
        ``e``, ...) when pandas is installed, else a dict of lists."""
        columns = self.client.json("GET", f"/v1/jobs/{self.id}/trace", params={"format": "json"})
        try:
            import pandas as pd
        except ImportError:
            return columns
        return pd.DataFrame(columns)

    def recording(self, path: str | Path) -> Path:
        """Write the ended job's Rerun recording to ``path`` (``rerun PATH`` opens it)."""
        r = self.client.request("GET", f"/v1/jobs/{self.id}/recording.rrd")
        out = Path(path)
        out.write_bytes(r.content)
        return out

    def stream(self, rate_hz: float = 50.0) -> Iterator[dict[str, Any]]:
        """The job's live stream: each WebSocket message as a dict (``type`` is ``state``,
        ``sample``, ``progress``, ``status``, ``lagged`` or ``final``), ending after ``final``."""
        base = self.client.url.replace("http://", "ws://", 1).replace("https://", "wss://", 1)
        url = f"{base}/v1/jobs/{self.id}/stream?rate_hz={rate_hz}"
        headers = {"authorization": f"Bearer {self.client.token}"} if self.client.token else None
        try:
            ws = connect(url, additional_headers=headers, max_size=None)
        except InvalidStatus as e:
            body = e.response.body.decode("utf-8", "replace") if e.response.body else ""
            raise _error(e.response.status_code, body) from e
        except OSError as e:
            raise Unreachable(f"cannot reach {url}: {e}") from e
        with ws:
            for raw in ws:
                msg = json.loads(raw)
                yield msg
                if msg.get("type") == "final":
                    return


class Sweep:
    """A sweep on a server."""

    def __init__(self, client: Client, sweep_id: str, points: int, unique_points: int) -> None:
        self.client = client
        self.id = sweep_id
        self.points = points
        self.unique_points = unique_points

    def __repr__(self) -> str:
        return f"Sweep({self.id!r}, points={self.points})"

    def info(self, sort: str | None = None, order: str = "asc") -> dict[str, Any]:
        """The sweep as ``GET /v1/sweeps/{id}`` returns it now (rows sorted by ``sort``)."""
        params = {"sort": sort, "order": order} if sort else None
        return self.client.json("GET", f"/v1/sweeps/{self.id}", params=params)

    def progress(self) -> dict[str, Any]:
        """The sweep's counts now (``points``, ``done``, ``progress``, ``by_status``), without its
        rows: ``GET /v1/sweeps/{id}?rows=false``, which reads no point's job."""
        return self.client.json("GET", f"/v1/sweeps/{self.id}", params={"rows": "false"})

    def wait(self, timeout: float | None = None) -> dict[str, Any]:
        """Wait until every point has ended, polling its counts; the sweep JSON (with its rows)
        then."""
        _wait(self.progress, lambda v: v["done"] == v["points"], timeout, f"sweep {self.id}")
        return self.info()

    def recording(self, path: str | Path, points: list[int] | None = None) -> Path:
        """Write the sweep's Rerun recording to ``path`` (``rerun PATH`` opens it): a recording
        comparing every point, and one per point of ``points`` (default: every point of a sweep
        of at most 100; ``[]``: none). Returns the path."""
        params = None if points is None else {"points": ",".join(str(i) for i in points)}
        r = self.client.request("GET", f"/v1/sweeps/{self.id}/recording.rrd", params=params)
        out = Path(path)
        out.write_bytes(r.content)
        return out

    def table(self, sort: str | None = None, order: str = "asc") -> Any:
        """One row per point: ``index``, one column per axis, ``status``, ``job_id``, then every
        metric (missing until the point has run, ``None`` where the run could not measure it).
        Sorted by ``sort``, the points that succeeded come first; those that diverged, failed or
        were cancelled come last in either order. A pandas DataFrame when pandas is installed,
        else a list of dicts."""
        v = self.info(sort, order)
        rows = []
        for r in v["rows"]:
            row: dict[str, Any] = {"index": r["index"], **r["values"]}
            row["status"] = r["status"]
            row["job_id"] = r["job_id"]
            metrics = r.get("metrics") or {}
            for k in METRIC_KEYS:
                row[k] = metrics.get(k)
            rows.append(row)
        try:
            import pandas as pd
        except ImportError:
            return rows
        return pd.DataFrame(rows)


class Margin:
    """A robustness-margin search on a server."""

    def __init__(self, client: Client, margin_id: str) -> None:
        self.client = client
        self.id = margin_id

    def __repr__(self) -> str:
        return f"Margin({self.id!r})"

    def info(self) -> dict[str, Any]:
        """The search as ``GET /v1/margins/{id}`` returns it now: ``status``, ``margin``,
        ``bracket``, ``runs`` and the ``pending`` run."""
        return self.client.json("GET", f"/v1/margins/{self.id}")

    def wait(self, timeout: float | None = None) -> dict[str, Any]:
        """Wait until the search has ended; its JSON then (``margin`` is the answer when
        ``status`` is ``succeeded``)."""
        return _wait(self.info, lambda v: v["status"] != "running", timeout, f"margin search {self.id}")

    def cancel(self) -> dict[str, Any]:
        """Cancel it, and its pending run's job; the search's JSON after."""
        return self.client.json("DELETE", f"/v1/margins/{self.id}")


class Design:
    """A design search on a server."""

    def __init__(self, client: Client, design_id: str, budget: int, cases: list[str]) -> None:
        self.client = client
        self.id = design_id
        self.budget = budget
        self.cases = cases

    def __repr__(self) -> str:
        return f"Design({self.id!r}, budget={self.budget})"

    def info(self) -> dict[str, Any]:
        """The search as ``GET /v1/designs/{id}`` returns it now: ``status``, ``best`` (its
        ``values``, per-case metrics, binding constraints and ``scenario``), ``history`` and the
        ``pending`` jobs."""
        return self.client.json("GET", f"/v1/designs/{self.id}")

    def wait(self, timeout: float | None = None) -> dict[str, Any]:
        """Wait until the search has ended; its JSON then (``best`` is the answer when ``status``
        is ``succeeded``)."""
        return _wait(self.info, lambda v: v["status"] != "running", timeout, f"design search {self.id}")

    def best_job(self) -> Job:
        """Submit the best design so far as a job."""
        best = self.info()["best"]
        if best is None:
            raise SeasimError(f"design search {self.id} has no evaluation yet")
        return self.client.submit(best["scenario"])

    def cancel(self) -> dict[str, Any]:
        """Cancel it, and the jobs of its pending candidates; the search's JSON after."""
        return self.client.json("DELETE", f"/v1/designs/{self.id}")

    def recording(self, path: str | Path) -> Path:
        """Write the search's Rerun recording to ``path`` (``rerun PATH`` opens it): the
        objective and each parameter against the evaluations so far. Returns the path."""
        r = self.client.request("GET", f"/v1/designs/{self.id}/recording.rrd")
        out = Path(path)
        out.write_bytes(r.content)
        return out
