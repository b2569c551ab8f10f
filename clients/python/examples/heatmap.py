"""A two-axis gain sweep on a seasim server, drawn as a heat map of one metric.

    SEASIM_URL=http://127.0.0.1:8080 python clients/python/examples/heatmap.py --out k1_k2.png
"""

from __future__ import annotations

# First: it selects matplotlib's Agg backend before pyplot is imported.
from example_cli import argument_parser

import matplotlib.pyplot as plt
import numpy as np

import seasim


def main() -> None:
    ap = argument_parser(__doc__, "heatmap.png")
    ap.add_argument("--metric", default="rms_error_rad", choices=seasim.METRIC_KEYS)
    ap.add_argument("--duration-s", type=float, default=2.0, help="simulated time of each point")
    ap.add_argument("--points", type=int, default=6, help="values per axis")
    args = ap.parse_args()

    spec = {
        "name": "c x k2",
        "base": {"duration_s": args.duration_s, "metrics": {"transient_s": min(1.0, args.duration_s / 3)}},
        "axes": [
            {"path": "gains.c", "range": {"start": 2, "stop": 40, "num": args.points, "log": True}},
            {"path": "gains.k2", "range": {"start": 1, "stop": 50, "num": args.points, "log": True}},
        ],
    }
    with seasim.Client(args.url) as client:
        sweep = client.sweep(spec)
        sweep.wait()
        table = sweep.table()

    grid = table.pivot(index="gains.k2", columns="gains.c", values=args.metric)
    values = grid.to_numpy(dtype=float)
    fig, ax = plt.subplots(figsize=(7, 5.5), constrained_layout=True)
    # One cell per point, the axes' values as tick labels (the grid is logarithmic in both).
    image = ax.imshow(np.log10(values), origin="lower", cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(grid.columns)), [f"{v:.3g}" for v in grid.columns])
    ax.set_yticks(range(len(grid.index)), [f"{v:.3g}" for v in grid.index])
    low, high = image.get_clim()
    for (row, col), v in np.ndenumerate(values):
        light = (np.log10(v) - low) / (high - low) > 0.6
        ax.text(col, row, f"{v:.2e}", ha="center", va="center", color="black" if light else "white", fontsize=8)
    ax.set_xlabel("gains.c (1/s)")
    ax.set_ylabel("gains.k2 (1/s)")
    ax.set_title(f"{args.metric} over a {args.points} x {args.points} sweep ({args.duration_s} s runs)")
    fig.colorbar(image, ax=ax, label=f"log10 {args.metric}")
    best = table.loc[table[args.metric].idxmin()]
    fig.savefig(args.out, dpi=120)
    print(f"sweep {sweep.id}: best {args.metric} = {best[args.metric]:.3e} at c = {best['gains.c']:.3g}, "
          f"k2 = {best['gains.k2']:.3g}; wrote {args.out}")


if __name__ == "__main__":
    main()
