"""The paper's value networks, with a remaining-steps input.

Both take the agent-centred belief ``[B, Nflux, 2N-1, 2N-1]`` (raw
probabilities) and the actions left after that belief ``[B, 1]`` (0 at the
horizon, where the value is 0 by definition) and return the expected sum of
the posterior entropies still to come, in nats, ``[B]``. The belief is scaled
by the number of hypotheses inside the net (a uniform prior reads 1) and the
output by the episode length, so Adam's steps are of a sensible size.
"""

from __future__ import annotations

import math

import torch
from torch import nn


class ValueNet(nn.Module):
    """Common interface of the FC and CNN nets."""

    arch = "?"

    def __init__(self, n_flux: int, m: int, steps: int):
        super().__init__()
        self.n_flux, self.m, self.steps = n_flux, m, steps
        self.in_scale = float(n_flux * ((m + 1) // 2) ** 2)
        self.ln_k = math.log(self.in_scale)
        self.out_scale = float(steps)

    def describe(self) -> dict:
        return {"arch": self.arch, "parameters": sum(p.numel() for p in self.parameters())}


class FcNet(ValueNet):
    """Three hidden layers of ``width`` ReLU units (the paper's FC net)."""

    arch = "fc"

    def __init__(self, n_flux: int, m: int, steps: int, width: int = 32, entropy_input: bool = True):
        super().__init__(n_flux, m, steps)
        self.width = width
        self.entropy_input = entropy_input
        d = n_flux * m * m
        self.extra = 3 if entropy_input else 1
        self.l1 = nn.Linear(d + self.extra, width)
        self.l2 = nn.Linear(width, width)
        self.l3 = nn.Linear(width, width)
        self.out = nn.Linear(width, 1)

    def features(self, steps_left: torch.Tensor, entropy: torch.Tensor | None) -> torch.Tensor:
        """The scalar inputs: t/T, and with ``entropy_input`` H/ln K and their product."""
        t = steps_left / self.steps
        if not self.entropy_input:
            return t
        h = entropy / self.ln_k
        return torch.cat([t, h, t * h], dim=1)

    def forward(self, belief: torch.Tensor, steps_left: torch.Tensor) -> torch.Tensor:
        flat = torch.flatten(belief, 1)
        ent = None
        if self.entropy_input:
            ent = -torch.sum(flat * torch.log(flat + 1e-30), dim=1, keepdim=True)
        x = torch.cat([flat * self.in_scale, self.features(steps_left, ent)], dim=1)
        return self.head(torch.relu(self.l1(x)))

    def head(self, z1: torch.Tensor) -> torch.Tensor:
        z = torch.relu(self.l2(z1))
        z = torch.relu(self.l3(z))
        return torch.flatten(self.out(z), 0) * self.out_scale

    @torch.no_grad()
    def folded(self, raw_to_centred: torch.Tensor, likelihood: torch.Tensor) -> "FoldedFc":
        """The first layer folded into per-position weights over the raw
        belief (3.6x fewer multiply-adds than over the centred tensor)."""
        w = self.l1.weight  # [width, D + extra]
        wb = w[:, : -self.extra] * self.in_scale  # [width, D]
        per_pos = wb.t()[raw_to_centred]  # [P, K, width]
        return FoldedFc(self, per_pos.contiguous(), w[:, -self.extra :].t().clone(), self.l1.bias.clone(), likelihood)

    def describe(self) -> dict:
        return {**super().describe(), "width": self.width, "hidden_layers": 3, "entropy_input": self.entropy_input}


class FoldedFc:
    """Fast no-grad evaluation of an :class:`FcNet` on raw beliefs."""

    def __init__(self, net: FcNet, per_pos: torch.Tensor, w_t: torch.Tensor, b1: torch.Tensor,
                 likelihood: torch.Tensor):
        self.net, self.per_pos, self.w_t, self.b1 = net, per_pos, w_t, b1
        # per cell c: [K, Nhits*width], the likelihood of each hit value folded
        # into the first layer, so successors need no posterior: the first
        # layer of s'_h is (p @ G[c])_h / P(h).
        p, h, k = likelihood.shape
        self.n_hits = h
        g = likelihood[:, :, :, None] * per_pos[:, None, :, :]  # [P, H, K, W]
        self.per_cell_hits = g.permute(0, 2, 1, 3).reshape(p, k, -1).contiguous()

    @torch.no_grad()
    def successor_values(self, belief, nxt, allowed, ph, ph_ent, steps_left, prune_p):
        """``v(s'_h, t-1)`` for every move and hit value of ``[B, K]`` beliefs
        (0 where ``P(h) <= prune_p``, the move is not allowed or ``t = 1``)."""
        need = allowed & (steps_left > 1)[:, None]
        bi, ai = need.nonzero(as_tuple=True)
        out = torch.zeros_like(ph)
        if bi.numel() == 0:
            return out
        cell = nxt[bi, ai]
        order = torch.argsort(cell, stable=True)
        bi, ai, cell = bi[order], ai[order], cell[order]
        counts = torch.bincount(cell, minlength=self.per_cell_hits.shape[0]).tolist()
        z = torch.empty(bi.numel(), self.per_cell_hits.shape[2], dtype=belief.dtype, device=belief.device)
        rows = belief[bi]
        start = 0
        for c, n in enumerate(counts):
            if n:
                torch.matmul(rows[start : start + n], self.per_cell_hits[c], out=z[start : start + n])
                start += n
        p = ph[bi, ai]  # [S, H]
        safe = p.clamp_min(1e-30)
        z = z.view(bi.numel(), self.n_hits, -1) / safe[:, :, None]
        t = (steps_left[bi] - 1).to(belief.dtype)[:, None].expand(-1, self.n_hits).reshape(-1, 1)
        ent = (ph_ent[bi, ai] / safe).reshape(-1, 1)
        extra = self.net.features(t, ent) @ self.w_t  # [S*H, width]
        z = z.reshape(-1, z.shape[-1]) + self.b1 + extra
        v = self.net.head(torch.relu(z)).view(-1, self.n_hits)
        # The value is a sum of entropies: never negative (a negative bootstrap
        # would let the min over actions run away).
        out[bi, ai] = torch.where(p > prune_p, v.clamp_min(0.0), torch.zeros_like(v))
        return out


class CnnNet(ValueNet):
    """Four 3x3 'same' conv layers of ``filters`` with ReLU, 2/2 average
    pooling (ceil) between them, and a linear output (the paper's CNN). The
    remaining steps enter as an extra constant input plane."""

    arch = "cnn"

    def __init__(self, n_flux: int, m: int, steps: int, filters: int = 32, layers: int = 4):
        super().__init__(n_flux, m, steps)
        self.filters, self.layers = filters, layers
        mods: list[nn.Module] = []
        c_in, side = n_flux + 1, m
        for k in range(layers):
            mods += [nn.Conv2d(c_in, filters, 3, padding=1), nn.ReLU()]
            if k < layers - 1:
                mods.append(nn.AvgPool2d(2, 2, ceil_mode=True))
                side = (side + 1) // 2
            c_in = filters
        self.body = nn.Sequential(*mods)
        self.out = nn.Linear(filters * side * side, 1)

    def forward(self, belief: torch.Tensor, steps_left: torch.Tensor) -> torch.Tensor:
        x = belief * self.in_scale
        plane = x[:, :1] * 0.0 + (steps_left / self.steps)[:, :, None, None]
        z = self.body(torch.cat([x, plane], dim=1))
        return torch.flatten(self.out(torch.flatten(z, 1)), 0) * self.out_scale

    def describe(self) -> dict:
        return {**super().describe(), "filters": self.filters, "conv_layers": self.layers}


def build(arch: str, n_flux: int, m: int, steps: int, width: int, entropy_input: bool = True) -> ValueNet:
    """``fc`` (``width`` units per layer) or ``cnn`` (``width`` filters)."""
    if arch == "fc":
        return FcNet(n_flux, m, steps, width, entropy_input)
    if arch == "cnn":
        return CnnNet(n_flux, m, steps, width)
    raise ValueError(f"unknown architecture {arch!r} (fc or cnn)")
