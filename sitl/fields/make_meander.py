#!/usr/bin/env python3
"""Writes sitl/fields/meander.npz, the example plume field file.

A simulator other than plumepilot's own plumes (which are Eq. 1's mean and
Lagrangian filaments): an Eulerian advection-diffusion solver on a 2-D
grid, written here with NumPy alone. A point source releases gas in puffs
(a Poisson process of random masses) into a wind whose direction meanders
(an Ornstein-Uhlenbeck process of the angle) and whose speed gusts; the
field is advected by a second-order upwind scheme, diffused with a constant
eddy diffusivity, and decays slowly. Frames are kept at `--sample-hz`
after a warm-up, in ppm.

The frame is the survey grid's (docs/sitl.md, "A plume field file"):
metres along the grid's +i axis (downwind of the survey's wind direction)
and +j axis, from the centre of grid cell (0, 0). The default covers an
11 x 11 grid of 10 m cells (-5 m to 105 m on both axes) with the source at
(27, 63) m, upwind and to one side of the start cell's (50, 50).

    target/pyenv/bin/python sitl/fields/make_meander.py            # the shipped file
    target/pyenv/bin/python sitl/fields/make_meander.py --help
"""

import argparse

import numpy as np


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="sitl/fields/meander.npz")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--spacing-m", type=float, default=3.0)
    p.add_argument("--origin-m", type=float, default=-6.0)
    p.add_argument("--points", type=int, default=38, help="grid points per axis")
    p.add_argument("--source-m", type=float, nargs=2, default=[27.0, 63.0])
    p.add_argument("--wind-m-s", type=float, default=3.0, help="mean wind speed along +i")
    p.add_argument("--meander-deg", type=float, default=30.0, help="sd of the wind direction")
    p.add_argument("--meander-s", type=float, default=8.0, help="correlation time of the direction")
    p.add_argument("--diffusivity-m2-s", type=float, default=0.3)
    p.add_argument("--puffs-hz", type=float, default=0.5)
    p.add_argument("--puff-ppm-m2", type=float, default=300.0, help="mean puff mass, ppm m^2")
    p.add_argument("--warmup-s", type=float, default=90.0)
    p.add_argument("--record-s", type=float, default=200.0)
    p.add_argument("--sample-hz", type=float, default=1.0)
    a = p.parse_args()

    rng = np.random.default_rng(a.seed)
    n, dx = a.points, a.spacing_m
    # The solver's domain extends past the recorded one so that nothing
    # reflects at the recorded edges.
    pad = 10
    m = n + 2 * pad
    c = np.zeros((m, m))
    dt = 0.4 * dx / (2.0 * a.wind_m_s)
    dt = min(dt, 0.2 * dx * dx / a.diffusivity_m2_s)
    src = [int(round((a.source_m[k] - a.origin_m) / dx)) + pad for k in range(2)]
    angle, gust = 0.0, 1.0
    sd = np.radians(a.meander_deg)
    frames, winds = [], []
    t, next_frame = 0.0, a.warmup_s
    end = a.warmup_s + a.record_s
    while t < end - 1e-9:
        # The wind: an OU direction about +i and a gusting speed.
        angle += -angle * dt / a.meander_s + sd * np.sqrt(2.0 * dt / a.meander_s) * rng.standard_normal()
        gust += -(gust - 1.0) * dt / 5.0 + 0.2 * np.sqrt(2.0 * dt / 5.0) * rng.standard_normal()
        u = a.wind_m_s * max(gust, 0.2) * np.array([np.cos(angle), np.sin(angle)])
        # Puffs at the source.
        for _ in range(rng.poisson(a.puffs_hz * dt)):
            c[src[0], src[1]] += rng.exponential(a.puff_ppm_m2) / (dx * dx)
        # Advection: second-order upwind differences along each axis.
        for axis in range(2):
            v = u[axis]
            if v >= 0:
                grad = (3 * c - 4 * np.roll(c, 1, axis) + np.roll(c, 2, axis)) / (2 * dx)
            else:
                grad = -(3 * c - 4 * np.roll(c, -1, axis) + np.roll(c, -2, axis)) / (2 * dx)
            c = c - dt * v * grad
        lap = (np.roll(c, 1, 0) + np.roll(c, -1, 0) + np.roll(c, 1, 1) + np.roll(c, -1, 1) - 4 * c) / (dx * dx)
        c = np.maximum(c + dt * a.diffusivity_m2_s * lap, 0.0) * np.exp(-dt / 600.0)
        # Open edges: what leaves the solver's domain is gone.
        c[:2, :] = c[-2:, :] = c[:, :2] = c[:, -2:] = 0.0
        t += dt
        if t >= next_frame - 1e-9:
            next_frame += 1.0 / a.sample_hz
            frame = c[pad : pad + n, pad : pad + n].astype(np.float32)
            frame[frame < 1e-3] = 0.0  # below any sensor's noise; compresses
            frames.append(frame)
            winds.append(u)
    conc = np.stack(frames).astype(np.float32)
    np.savez_compressed(
        a.out,
        concentration=conc,
        sample_hz=np.float64(a.sample_hz),
        origin_m=np.array([a.origin_m, a.origin_m]),
        spacing_m=np.float64(dx),
        source_m=np.array(a.source_m),
        wind_m_s=np.array(winds),
    )
    near = conc[:, src[0] - pad + 2, src[1] - pad]
    print(
        f"{a.out}: {conc.shape} frames x points, max {conc.max():.1f} ppm, "
        f"6 m downwind of the source: mean {near.mean():.2f} ppm, above 0.2 ppm {np.mean(near > 0.2):.0%}"
    )


if __name__ == "__main__":
    main()
