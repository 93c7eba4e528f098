"""Prints the field table of docs/results.md from docs/results/field/*.json
(written by docs/results/field-table.sh)."""
import json
import pathlib

here = pathlib.Path(__file__).parent / "field"
ROWS = [
    ("paper", "paper (centred source, model atmosphere)"),
    ("continuous", "continuous source"),
    ("continuous-sd05", "continuous + 0.5 m position error"),
    ("continuous-sd05-V05", "... with V/D x0.5"),
    ("continuous-sd05-V15", "... with V/D x1.5"),
    ("continuous-sd05-V2", "... with V/D x2"),
    ("continuous-sd05-zero03", "... with intermittency 0.3"),
    ("continuous-sd05-wind15", "... with a 15-degree wind offset"),
]
cols = [
    "paper-infotaxis",
    "field-infotaxis",
    "field-source-infotaxis",
    "paper-fc-success",
    "field-subcell3-infotaxis",
    "field-fc-field",
]

def main():
    print("| world | " + " | ".join(cols) + " |")
    print("|---" * (len(cols) + 1) + "|")
    for key, label in ROWS:
        cells = []
        for col in cols:
            f = here / f"{key}--{col}.json"
            if not f.exists():
                cells.append("-")
                continue
            r = json.loads(f.read_text())
            lo, hi = r["success_ci95"]
            cells.append(
                f"{100 * r['success']:.1f} ({100 * lo:.1f}-{100 * hi:.1f}) / "
                f"{100 * r['confidently_wrong']:.1f} / {r['location_error_m']['median']:.1f} m"
            )
        print(f"| {label} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
