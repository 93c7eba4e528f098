"""The fleet table of docs/results.md from docs/results/fleet/*.json
(written by docs/results/fleet.sh).

Per fleet size and plume: sure and right / sure and wrong (with the
share of sure answers that are right), mean flight time from take-off to
the end (the longest member's), observations lost, flights whose members
ended with equal beliefs, and the fleet's traffic per drone. "Time to the
single drone's rate" is the flight time by which this fleet has as many
sure-and-right flights as the single drone has in all (the single drone's
own time being that of its slowest sure-and-right flight), and its ratio
to the single drone's.
"""

import json
import pathlib

root = pathlib.Path(__file__).parent / "fleet"


def load(name):
    p = root / f"{name}.json"
    return json.loads(p.read_text()) if p.exists() else None


def sure_right(r):
    return [f for f in r["results"] if f["completed"] and f["reason"] == "sure" and f["right_location"]]


def time_to(r, count):
    """Flight time by which `count` flights ended sure and right."""
    times = sorted(f["flight_s"] for f in sure_right(r))
    return times[count - 1] if 0 < count <= len(times) else float("inf")


print("| plume | drones | sure and right | sure and wrong | right among sure | mean flight s | time to 1 drone's rate, s (ratio) | lost | beliefs equal | traffic B/s per drone |")
print("|---|---|---|---|---|---|---|---|---|---|")
for plume in ["mean", "filament"]:
    single = load(f"1-{plume}")
    if single is None:
        continue
    target = len(sure_right(single))
    t1 = time_to(single, target)
    extra = ([f"3-{plume}-loss30"] if plume == "mean" else []) + [f"3-{plume}-noturns", f"3-{plume}-spacing3"]
    for name in [f"{n}-{plume}" for n in (1, 2, 3, 4)] + extra:
        r = load(name)
        if r is None:
            continue
        a = r["answers"]
        sure = a["sure_right"] + a["sure_wrong"]
        right_share = a["sure_right"] / sure if sure > 0 else float("nan")
        t = time_to(r, target)
        label = name.split("-")[0] + {"loss30": " (30% loss)", "noturns": " (claims, no turns)", "spacing3": " (slots 3 cells apart)"}.get(name.split("-")[-1], "")
        print(
            f"| {plume} | {label} | {100 * a['sure_right']:.1f}% | {100 * a['sure_wrong']:.1f}% | {100 * right_share:.0f}% "
            f"| {a['flight_s_mean']:.0f} | {t:.0f} ({t / t1:.2f}) | {r.get('lost', 0)} | {100 * r.get('beliefs_equal', 1):.1f}% "
            f"| {r.get('fleet_bytes_per_s_max', 0):.0f} |"
        )
