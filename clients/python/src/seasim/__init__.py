"""Python client of the seasim service.

``Client`` talks to one server (``SEASIM_URL`` and ``SEASIM_TOKEN`` by default); ``Job``,
``Sweep``, ``Margin`` and ``Design`` are handles on work submitted to it. Answers are the server's JSON as dicts; a trace and
a sweep's table are pandas DataFrames when pandas is installed.
"""

from ._client import (
    DEFAULT_URL,
    Client,
    Design,
    Job,
    Margin,
    Refused,
    SeasimError,
    ServerError,
    Sweep,
    Unauthorized,
    Unreachable,
)
from ._metrics import METRIC_KEYS, MOTOR_METRIC_KEYS

__all__ = [
    "DEFAULT_URL",
    "METRIC_KEYS",
    "MOTOR_METRIC_KEYS",
    "Client",
    "Design",
    "Job",
    "Margin",
    "Refused",
    "SeasimError",
    "ServerError",
    "Sweep",
    "Unauthorized",
    "Unreachable",
]
