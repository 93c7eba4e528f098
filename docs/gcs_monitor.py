#!/usr/bin/env python3
"""Print plumepilot's live estimate from a MAVLink stream (pymavlink), and draw its live map.

    python3 docs/gcs_monitor.py [--listen udpin:127.0.0.1:14550] [--exit-on-estimate] [--timeout S]
    python3 docs/gcs_monitor.py --map [--save-frames DIR] [--headless]

Point the daemon at it with `plumepilot demo --gcs udpout:127.0.0.1:14550`
(or `[link] gcs = ...` for `fly`). Prints one line per observation from the
PP_* NAMED_VALUE_FLOATs and every `PP:` STATUSTEXT; see docs/telemetry.md.
With a port of 0 it binds a free port and prints `listening HOST:PORT` first.

With `--map` it also draws the live map (matplotlib): the position posterior
over the grid's cells, the drone's track, the estimate and its 95% radius,
redrawn at every update the daemon sends (TUNNEL frames of payload type
0x8051, layout in docs/telemetry.md, "The live map"); `--save-frames DIR`
writes each drawing as DIR/map-STEP.png, and `--headless` draws without a
window (also the default when no display is available).
"""

import argparse
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

MAP_PAYLOAD_TYPE = 0x8051
MAP_HEADER = 24
MAP_CELLS_PER_CHUNK = 104
ORDER = ["PP_STEP", "PP_HITS", "PP_ENTROPY", "PP_EST_N", "PP_EST_E", "PP_FLUX", "PP_PROB"]
# Sent once, at the end: the answer in metres and its 95% radius.
ANSWER = ["PP_POS_N", "PP_POS_E", "PP_R95"]


class LiveMap:
    """Reassembles the map's chunks and draws each complete update."""

    def __init__(self, save_dir, headless):
        import matplotlib

        if headless or not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            matplotlib.use("Agg")
        import matplotlib.colors as colors
        import matplotlib.pyplot as plt

        self.plt = plt
        self.colors = colors
        self.save_dir = save_dir
        if save_dir:
            os.makedirs(save_dir, exist_ok=True)
        self.chunks = {}
        self.track = []
        self.bytes = 0
        self.frames = 0
        self.fig, self.ax = plt.subplots(figsize=(6, 5.4), dpi=100)
        self.colorbar = None
        if matplotlib.get_backend().lower() != "agg":
            plt.ion()
            plt.show(block=False)

    def chunk(self, msg):
        if msg.payload_type != MAP_PAYLOAD_TYPE:
            return
        p = bytes(msg.payload[: msg.payload_length])
        # Frame bytes on the wire: header, TUNNEL's fixed fields, CRC.
        self.bytes += len(p) + 17
        if len(p) < MAP_HEADER or p[0] != 1:
            return
        seq, index, count = p[1], p[2], p[3]
        parts = self.chunks.setdefault(seq, {})
        parts[index] = p
        if len(parts) == count:
            del self.chunks[seq]
            self.draw([parts[k] for k in range(count)])
        # Forget updates whose chunks were lost.
        for old in [k for k in self.chunks if (seq - k) % 256 > 8]:
            del self.chunks[old]

    def draw(self, parts):
        import struct

        h = parts[0]
        n, ended = h[4], bool(h[5] & 1)
        step = struct.unpack_from("<H", h, 6)[0]
        drone_i, drone_j, hits = h[8], h[9], h[10]
        est_i, est_j, r95, cell_m = (v / 100.0 for v in struct.unpack_from("<4H", h, 12))
        pmax = struct.unpack_from("<f", h, 20)[0]
        q = b"".join(p[MAP_HEADER:] for p in parts)[: n * n]
        p = [0.0 if b == 0 else pmax * 10 ** (4.0 * (b - 1) / 254.0 - 4.0) for b in q]
        total = sum(p) or 1.0
        if not self.track or self.track[-1] != (drone_i, drone_j):
            self.track.append((drone_i, drone_j))
        # Rows are j (crosswind), columns i (downwind): the wind blows left to right.
        img = [[p[i * n + j] / total for i in range(n)] for j in range(n)]
        ax = self.ax
        ax.clear()
        # Four decades, as the payload carries: the tail matters as much as the peak.
        top = max(max(row) for row in img) or 1.0
        cmap = self.plt.get_cmap("viridis").with_extremes(bad=self.plt.get_cmap("viridis")(0.0))
        norm = self.colors.LogNorm(vmin=top * 1e-4, vmax=top)
        masked = [[v if v > 0 else float("nan") for v in row] for row in img]
        extent = (-0.5, n - 0.5, -0.5, n - 0.5)
        shown = ax.imshow(masked, origin="lower", cmap=cmap, norm=norm, interpolation="nearest", extent=extent)
        if self.colorbar is None:
            self.colorbar = self.fig.colorbar(shown, ax=ax, label="P(source in cell), log scale")
        else:
            self.colorbar.update_normal(shown)
        ti, tj = zip(*self.track)
        ax.plot(ti, tj, "-o", color="red", linewidth=2, markersize=4, label="track")
        ax.plot([est_i], [est_j], "x", color="white", markersize=12, markeredgewidth=3, label="estimate")
        ax.add_patch(self.plt.Circle((est_i, est_j), r95, fill=False, color="white", linestyle="--", linewidth=1.5))
        ax.set_xlim(-0.5, n - 0.5)
        ax.set_ylim(-0.5, n - 0.5)
        ax.set_xlabel(f"i, downwind (cells of {cell_m:g} m)")
        ax.set_ylabel("j, crosswind (cells)")
        state = "final" if ended else f"step {step}"
        ax.set_title(f"plumepilot live map, {state}: hits {hits}, 95% within {r95 * cell_m:.0f} m", fontsize=10)
        ax.legend(loc="upper right", fontsize=8)
        self.fig.canvas.draw_idle()
        self.frames += 1
        if self.save_dir:
            name = "map-final.png" if ended else f"map-{step:04d}.png"
            self.fig.savefig(os.path.join(self.save_dir, name))
        else:
            self.plt.pause(0.001)
        print(
            f"map step {step} cells {n}x{n} estimate {est_i:.2f},{est_j:.2f} r95 {r95 * cell_m:.1f} m"
            f"{' final' if ended else ''}",
            flush=True,
        )


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--listen", default="udpin:127.0.0.1:14550")
    ap.add_argument("--exit-on-estimate", action="store_true", help="stop after the final estimate")
    ap.add_argument("--timeout", type=float, default=0.0, help="give up after S seconds (0: never)")
    ap.add_argument("--map", action="store_true", help="draw the live map (matplotlib)")
    ap.add_argument("--save-frames", metavar="DIR", help="with --map: save each drawing as DIR/map-STEP.png")
    ap.add_argument("--headless", action="store_true", help="with --map: no window (matplotlib's Agg)")
    args = ap.parse_args()
    live = LiveMap(args.save_frames, args.headless) if args.map else None
    types = ["NAMED_VALUE_FLOAT", "STATUSTEXT"] + (["TUNNEL"] if live else [])
    conn = mavutil.mavlink_connection(args.listen, source_system=250, source_component=190)
    host, port = conn.port.getsockname()[:2]
    print(f"listening {host}:{port}", flush=True)
    values = {}
    answer = {}
    deadline = time.monotonic() + args.timeout if args.timeout > 0 else None
    while deadline is None or time.monotonic() < deadline:
        msg = conn.recv_match(type=types, blocking=True, timeout=0.5)
        if msg is None:
            continue
        if msg.get_type() == "TUNNEL":
            live.chunk(msg)
        elif msg.get_type() == "NAMED_VALUE_FLOAT":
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
                    if live:
                        print(f"map frames {live.frames} bytes {live.bytes}", flush=True)
                    return 0
    return 1 if args.exit_on_estimate else 0


if __name__ == "__main__":
    sys.exit(main())
