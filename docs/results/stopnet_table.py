"""The rows of docs/results.md's stop-rule net tables from the JSON files
that docs/results/stopnet.sh wrote:
python3 docs/results/stopnet_table.py [DIR]  (default docs/results/stopnet;
docs/results/stopnet/whole holds the rows planned on the whole belief);
python3 docs/results/stopnet_table.py --compare  (whole belief against
cells, both planners); docs/results/stopnet/seeds200 holds the 200-seed
flights (11 x 11 and 21 x 21, grid21-*) and infotaxis's at twice the budget
(long-*), docs/results/stopnet/seeds60 the 60-seed 41 x 41 flights."""

import json
import sys
from pathlib import Path

ROOT = Path(__file__).parent / "stopnet"
COMPARE = sys.argv[1:] == ["--compare"]
HERE = Path(sys.argv[1]) if len(sys.argv) > 1 and not COMPARE else ROOT
NAMES = ([f"eval-{w}" for w in ("continuous-sd05", "continuous-sd05-V2", "continuous-sd05-wind15")]
         + [f"flights-{p}" for p in ("mean", "filament")] + ["grid21"]
         + [f"grid{n}-{p}" for n in (21, 41) for p in ("mean", "filament")]
         + [f"long-{p}" for p in ("mean", "filament")])


def brief(path: Path) -> str:
    if not path.exists():
        return "(not run)"
    a = json.loads(path.read_text())["answers"]
    return f"{100 * a['sure_right']:.1f} / {100 * a['sure_wrong']:.1f}%, {a['steps_mean']:.1f}"


if COMPARE:
    print("| run | infotaxis, whole belief | infotaxis, on cells | net, whole belief | net, on cells |")
    print("|---|---|---|---|---|")
    for name in NAMES:
        cells = [brief(d / f"{name}-{who}.json") for who in ("infotaxis", "net") for d in (ROOT / "whole", ROOT)]
        print(f"| {name} | " + " | ".join(cells) + " |")
    sys.exit(0)


def row(name: str) -> str:
    path = HERE / f"{name}.json"
    if not path.exists():
        return ""
    a = json.loads(path.read_text())["answers"]
    err = a["position_error_m"]
    # The widest gap between right and stated among bins of 10 surveys or
    # more (+: right more often than stated, under-confident).
    gaps = [b["right"] - b["stated_p"] for b in a["position_calibration"] if b["surveys"] >= 10]
    gap = f"{100 * max(gaps, key=abs):+.0f}" if gaps else "-"
    cov = "/".join(f"{100 * c:.0f}" for c in a["radius_coverage"])
    return (f"| {name} | {100 * a['sure_right']:.1f}% | {100 * a['sure_wrong']:.1f}% | {a['steps_mean']:.1f} |"
            f" {err['median']:.1f} / {err['p90']:.1f} m | {cov}% | {100 * a['coverage_90']:.0f}% | {gap} |")


print("| run | sure and right | sure and wrong | mean moves | position error median / p90 | 50/90/95% disks hold the source | 90% region holds it | widest calibration gap, right minus stated, points (bins of 10+) |")
print("|---|---|---|---|---|---|---|---|")
for name in NAMES:
    for who in ("infotaxis", "net"):
        line = row(f"{name}-{who}")
        if line:
            print(line)
