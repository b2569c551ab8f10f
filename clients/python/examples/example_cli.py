"""What the examples in this folder share: matplotlib without a display (they write PNG files) and
the command line each starts from, `--out` and `--url`. An example imports this module before
`matplotlib.pyplot`, so that the Agg backend is chosen first."""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")


def argument_parser(doc: str | None, out: str) -> argparse.ArgumentParser:
    """A parser that shows `doc` (the example's docstring) as its help and takes `--out` (the PNG
    file to write, `out` by default) and `--url` (the server; `SEASIM_URL` when left out)."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=out, help="PNG file to write")
    ap.add_argument("--url", default=None, help="server URL (default: SEASIM_URL)")
    return ap
