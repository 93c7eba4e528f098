#!/usr/bin/env python3
"""Prints the tables of docs/results.md, "Answers in metres", from the JSON
that docs/results/position.sh wrote to docs/results/position/."""
import json
import os
import sys

HERE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "position")


def load(name):
    path = os.path.join(HERE, name + ".json")
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def answers(d):
    return d["answers"] if "answers" in d and d["answers"] else None


def cell(d):
    """sure and right / sure and wrong / answered (%), error median and p90
    at the end (m), 50/90/95% disk coverage (%), worst bin gap (points, bins
    of >= 100 surveys), mean moves."""
    a = answers(d)
    if a is None:
        return "-"
    e = a["position_error_m"]
    cov = a["radius_coverage"]
    gaps = [abs(b["right"] - b["stated_p"]) * 100 for b in a["position_calibration"] if b["surveys"] >= 100]
    gap = "%.1f" % max(gaps) if gaps else "nan"
    return "%.1f / %.1f / %.1f, %.1f / %.1f m, cov %.0f/%.0f/%.0f, bin gap %s, %.0f moves" % (
        100 * a["sure_right"], 100 * a["sure_wrong"], 100 * a["answered"], e["median"], e["p90"],
        100 * cov[0], 100 * cov[1], 100 * cov[2], gap, a["steps_mean"])


def bins(d):
    a = answers(d)
    out = []
    for b in a["position_calibration"]:
        if b["surveys"] == 0:
            out.append("-")
        else:
            out.append("%.0f%% of %d (%.0f%%)" % (100 * b["right"], b["surveys"], 100 * b["stated_p"]))
    return out


def main():
    rows = [("flights, mean plume", "default-mean", "long-mean"),
            ("flights, filament plume", "default-filament", "long-filament"),
            ("flights, mean plume, plain Bayes", "plain-default-mean", "plain-long-mean"),
            ("flights, filament plume, plain Bayes", "plain-default-filament", "plain-long-filament"),
            ("three drones, mean plume", "fleet3-mean", None),
            ("three drones, filament plume", "fleet3-filament", None)]
    worlds = ["paper", "continuous", "continuous-sd05", "continuous-sd05-V05", "continuous-sd05-V15",
              "continuous-sd05-V2", "continuous-sd05-zero03", "continuous-sd05-wind15"]
    print("| world | default (600 s, 150 moves) | twice the budget (1200 s, 240 moves) |")
    print("|---|---|---|")
    for label, a, b in rows:
        da, db = load(a), load(b) if b else None
        if da is None:
            continue
        print("| %s | %s | %s |" % (label, cell(da), cell(db) if db else "-"))
    for w in worlds:
        d = load("eval-" + w)
        if d is not None:
            print("| eval: %s | %s | - |" % (w, cell(d)))
    print()
    print("| | p < 0.5 | 0.5-0.75 | 0.75-0.9 | 0.9-0.95 | 0.95-0.99 | >= 0.99 |")
    print("|---|---|---|---|---|---|---|")
    for label, name in [("flights, mean", "default-mean"), ("flights, filament", "default-filament"),
                        ("flights, mean, twice the budget", "long-mean"),
                        ("flights, filament, twice the budget", "long-filament"),
                        ("flights, filament, plain Bayes", "plain-default-filament"),
                        ("flights, filament, plain Bayes, twice the budget", "plain-long-filament")] + \
            [("eval: " + w, "eval-" + w) for w in worlds]:
        d = load(name)
        if d is not None:
            print("| %s | %s |" % (label, " | ".join(bins(d))))
    print()
    print("| filament, 100 flights, moves (no time budget) | plain Bayes | temper 0.8 | repeat correlation 0.05 |")
    print("|---|---|---|---|")
    for steps in (60, 120, 240):
        cells = []
        for v in ("plain", "temper-0.8", "repeat-0.05"):
            d = load("depend-%s-%d" % (v, steps))
            cells.append(cell(d) if d else "-")
        print("| %d | %s |" % (steps, " | ".join(cells)))
    print()
    t0, t1 = load("timing-cell-default"), load("timing-position-plain")
    if t0 and t1:
        print("timing, 200 filament flights: cell default %.1f s, position belief (plain Bayes) %.1f s (%.2fx)" % (
            t0["wall_s"], t1["wall_s"], t1["wall_s"] / t0["wall_s"]))
        print("cell default: " + cell(t0).replace("cov", "cov (disks)"))


if __name__ == "__main__":
    sys.exit(main())
