"""Run the paper's scenario on a seasim server and save reference vs response and the tracking
error as a PNG.

    SEASIM_URL=http://127.0.0.1:8080 python clients/python/examples/paper.py --out paper.png
"""

from __future__ import annotations

# First: it selects matplotlib's Agg backend before pyplot is imported.
from example_cli import argument_parser

import matplotlib.pyplot as plt

import seasim


def main() -> None:
    ap = argument_parser(__doc__, "paper.png")
    args = ap.parse_args()

    with seasim.Client(args.url) as client:
        job = client.submit({"name": "the paper's scenario"})  # every field at the paper's value
        end = job.wait()
        if end["status"] != "succeeded":
            raise SystemExit(f"job {job.id} ended {end['status']}: {end.get('error') or end['result'].get('message')}")
        trace = job.trace()
        m = end["result"]["metrics"]

    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(9, 6), constrained_layout=True)
    ax1.plot(trace["t"], trace["phi_d"], label=r"reference $\varphi_d$", color="black", linestyle="--")
    ax1.plot(trace["t"], trace["phi"], label=r"response $\varphi$", color="tab:blue")
    ax1.set_ylabel("hip angle (rad)")
    ax1.legend(loc="upper right")
    ax1.set_title("UXA-90 hip, SEA under backstepping sliding-mode control")
    ax2.plot(trace["t"], trace["e"] * 1e3, color="tab:red")
    ax2.set_ylabel(r"error $e = \varphi_d - \varphi$ (mrad)")
    ax2.set_xlabel("t (s)")
    ax2.set_title(
        f"max |e| after the transient {m['max_abs_error_after_transient_rad']:.3e} rad, "
        f"RMS {m['rms_error_rad']:.3e} rad",
        fontsize=10,
    )
    fig.savefig(args.out, dpi=120)
    print(f"job {job.id}: wrote {args.out}")


if __name__ == "__main__":
    main()
