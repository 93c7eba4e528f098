"""plumetrain: train value networks for plumepilot's source-term estimation.

The physics (hit kernel, caps, grid) comes from the Rust crate through
``plumepilot kernel --out DIR``; this package never recomputes the plume.
"""

__version__ = "0.1.0"
