#!/usr/bin/env python3
"""Print plumepilot's live estimate from a MAVLink stream (pymavlink).

    python3 docs/gcs_monitor.py [--listen udpin:127.0.0.1:14550] [--exit-on-estimate] [--timeout S]

Point the daemon at it with `plumepilot demo --gcs udpout:127.0.0.1:14550`
(or `[link] gcs = ...` for `fly`). Prints one line per observation from the
PP_* NAMED_VALUE_FLOATs and every `PP:` STATUSTEXT; see docs/telemetry.md.
With a port of 0 it binds a free port and prints `listening HOST:PORT` first.
"""

import argparse
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

ORDER = ["PP_STEP", "PP_HITS", "PP_ENTROPY", "PP_EST_N", "PP_EST_E", "PP_FLUX", "PP_PROB"]
# Sent once, at the end: the answer in metres and its 95% radius.
ANSWER = ["PP_POS_N", "PP_POS_E", "PP_R95"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--listen", default="udpin:127.0.0.1:14550")
    ap.add_argument("--exit-on-estimate", action="store_true", help="stop after the final estimate")
    ap.add_argument("--timeout", type=float, default=0.0, help="give up after S seconds (0: never)")
    args = ap.parse_args()
    conn = mavutil.mavlink_connection(args.listen, source_system=250, source_component=190)
    host, port = conn.port.getsockname()[:2]
    print(f"listening {host}:{port}", flush=True)
    values = {}
    answer = {}
    deadline = time.monotonic() + args.timeout if args.timeout > 0 else None
    while deadline is None or time.monotonic() < deadline:
        msg = conn.recv_match(type=["NAMED_VALUE_FLOAT", "STATUSTEXT"], blocking=True, timeout=0.5)
        if msg is None:
            continue
        if msg.get_type() == "NAMED_VALUE_FLOAT":
            name = msg.name.rstrip("\x00") if isinstance(msg.name, str) else msg.name.decode().rstrip("\x00")
            if name in ANSWER:
                answer[name] = msg.value
                if name == "PP_R95" and all(k in answer for k in ANSWER):
                    print("answer N {:.1f} E {:.1f} within {:.1f} m (95%)".format(*(answer[k] for k in ANSWER)), flush=True)
            elif name in ORDER:
                values[name] = msg.value
                if name == "PP_PROB" and all(k in values for k in ORDER):
                    print(
                        "step {:.0f} hits {:.0f} entropy {:.3f} estimate N {:.1f} E {:.1f} flux {:g} p {:.3f}".format(
                            *(values[k] for k in ORDER)
                        ),
                        flush=True,
                    )
                    values.clear()
        else:
            text = msg.text.rstrip("\x00") if isinstance(msg.text, str) else msg.text.decode().rstrip("\x00")
            if text.startswith("PP:"):
                print(f"status[{msg.severity}] {text}", flush=True)
                if args.exit_on_estimate and text.startswith("PP: estimate"):
                    return 0
    return 1 if args.exit_on_estimate else 0


if __name__ == "__main__":
    sys.exit(main())
