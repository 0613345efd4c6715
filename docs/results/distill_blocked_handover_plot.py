"""docs/results/distill_blocked_handover_curve.png: validation safe success of the ReachBlocked-v0 students
against planner labels, the linear student alone (its DAgger rounds 0-3) and with the handover (rounds 0-2 of
the run that bundled it), the planner's on the same 20 validation seeds as a line.

    python docs/results/distill_blocked_handover_plot.py
"""

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

HERE = Path(__file__).parent


def rows(name: str) -> list[dict]:
    with open(HERE / name) as fh:
        return list(csv.DictReader(fh))


def main() -> None:
    alone, handover = rows("distill_blocked_linear2_curve.csv"), rows("distill_blocked_handover_curve.csv")
    fig, ax = plt.subplots(figsize=(7, 4))
    for data, label, style in ((alone, "linear student alone", "o--"),
                               (handover, "linear student, greedy reach inside 0.2 m", "o-")):  # fmt: skip
        own = [r for r in data if r["agent"] == "distilled"]
        x = [int(r["labels"]) / 1000 for r in own]
        ax.plot(x, [float(r["safe_success"]) for r in own], style, label=label)
        for r, xi in zip(own, x):
            ax.annotate(f"r{r['round']}", (xi, float(r["safe_success"])), fontsize=8,
                        textcoords="offset points", xytext=(3, -12))  # fmt: skip
    planner = [r for r in handover if r["agent"] == "planner"][0]
    ax.axhline(float(planner["safe_success"]), color="k", lw=0.8, label="planner")
    ax.set_xlabel("planner labels (thousands)")
    ax.set_ylabel("validation safe success (n = 20)")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title("CFSR/ReachBlocked-v0: the planner distilled by DAgger")
    ax.legend(fontsize=8, loc="center right")
    fig.tight_layout()
    fig.savefig(HERE / "distill_blocked_handover_curve.png", dpi=110)


if __name__ == "__main__":
    main()
