"""Prints the "sure answers" table of docs/results.md from
docs/results/sure/*.json (written by docs/results/sure-table.sh)."""
import json
import pathlib
import sys

from field_table import ROWS

here = pathlib.Path(__file__).parent / "sure"
rows = [(key, f"eval: {label}") for key, label in ROWS] + [
    ("flights-mean", "flights: mean plume"),
    ("flights-filament", "flights: filament plume"),
]
planners = sys.argv[1:] or ["field-default", "field-plain", "paper-infotaxis", "field-fc-field"]


def cell(a):
    """sure and right / sure and wrong / answered, mean steps, worst bin."""
    worst = max(
        (abs(b["right"] - b["stated_p"]) for b in a["location_calibration"] if b["surveys"] >= 100),
        default=float("nan"),
    )
    return (
        f"{100 * a['sure_right']:.1f} / {100 * a['sure_wrong']:.1f} / {100 * a['answered']:.1f}, "
        f"{a['steps_mean']:.1f} st, cov90 {100 * a['coverage_90']:.1f}, bin gap {100 * worst:.1f}"
    )


print("| world | " + " | ".join(planners) + " |")
print("|---" * (len(planners) + 1) + "|")
for key, label in rows:
    cells = []
    for p in planners:
        f = here / f"{key}--{p}.json"
        cells.append(cell(json.loads(f.read_text())["answers"]) if f.exists() else "-")
    print(f"| {label} | " + " | ".join(cells) + " |")
