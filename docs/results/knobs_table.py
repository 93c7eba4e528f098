"""Prints the knobs table of docs/results.md ("Sure answers") from
docs/results/knobs/*.json (written by docs/results/knobs.sh)."""
import json
import pathlib

here = pathlib.Path(__file__).parent / "knobs"
names = [
    "plain", "temper-0.7", "temper-0.5", "temper-0.3", "dispersion-0.5", "dispersion-1.5",
    "meander-20", "subcell-2", "subcell-2-temper-0.7", "subcell-3", "subcell-3-temper-0.7",
    "dispersion-0.5-temper-0.8",
]


def cell(f):
    if not f.exists():
        return "-"
    r = json.loads(f.read_text())
    a = r["answers"]
    top = [b for b in a["location_calibration"] if b["p_lo"] >= 0.95 and b["surveys"] > 0]
    n = sum(b["surveys"] for b in top)
    right = sum(b["right"] * b["surveys"] for b in top) / max(n, 1)
    said = sum(b["stated_p"] * b["surveys"] for b in top) / max(n, 1)
    return (f"{100 * a['sure_right']:.1f} / {100 * a['sure_wrong']:.1f} "
            f"(p >= 0.95: {100 * right:.0f}% right, said {100 * said:.0f}%; {r['flights']} flights)")


print("| belief | mean plume | filament plume |")
print("|---|---|---|")
for name in names:
    print(f"| `{name}` | {cell(here / f'{name}-mean.json')} | {cell(here / f'{name}-filament.json')} |")
