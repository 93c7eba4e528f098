"""One-step lookahead with a value function: the paper's Eq. 13, batched."""

from __future__ import annotations

from typing import Callable, Optional

import torch

from .nets import CnnNet, FcNet, ValueNet
from .physics import Physics, World

ValueFn = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]


def value_fn(net: ValueNet, phys: Physics) -> ValueFn:
    """The net as the planner uses it, without gradients: for the FC net its
    folded form (``successor_values`` over whole successor sets), otherwise
    ``v(belief [S, K], pos [S], steps_left [S]) -> [S]``."""
    if isinstance(net, FcNet):
        return net.folded(phys.raw_to_centred, phys.likelihood)

    @torch.no_grad()
    def cnn(belief, pos, steps_left):
        assert isinstance(net, CnnNet)
        return net(phys.centred(belief, pos), steps_left[:, None].to(belief.dtype)).clamp_min(0.0)

    return cnn


@torch.no_grad()
def q_values(
    phys: Physics,
    belief: torch.Tensor,
    pos: torch.Tensor,
    steps_left: torch.Tensor,
    v: Optional[ValueFn],
    prune_p: float = 1e-6,
    chunk: int = 512,
    terminal: float = 0.0,
    threshold: float = 0.5,
) -> torch.Tensor:
    """``Q[b, a] = sum_h P(h|s,a) [H(s'_h) + v(s'_h, t-1)]`` for ``[B, K]``
    beliefs with ``steps_left`` actions left (this one included); ``inf``
    for moves off the grid. Successors with ``P(h) <= prune_p`` contribute
    their entropy but skip the net (an error of at most ``prune_p * vmax``
    each). ``v = None`` is infotaxis.

    ``terminal`` (nats) is the horizon's value ``v(s, 0) = terminal * (1 -
    E[success | s])``; 0 (the paper) leaves only the entropies."""
    out = []
    if v is not None and not hasattr(v, "successor_values"):
        chunk = min(chunk, 48)  # posteriors and centred tensors are built per successor
    for s in range(0, belief.shape[0], chunk):
        b, p, t = belief[s : s + chunk], pos[s : s + chunk], steps_left[s : s + chunk]
        ph, ph_ent, nxt, allowed = phys.outcome_terms(b, p)
        q = ph_ent.sum(-1)
        last = t == 1
        if terminal > 0 and bool(last.any()):
            mass = phys.success_mass(b[last], nxt[last], ph[last], threshold).sum(-1)
            q[last] = q[last] + terminal * (1.0 - mass)
        if v is not None and hasattr(v, "successor_values"):
            q = q + (ph * v.successor_values(b, nxt, allowed, ph, ph_ent, t, prune_p)).sum(-1)
        elif v is not None:
            need = allowed[:, :, None] & (ph > prune_p) & (t > 1)[:, None, None]
            bi, ai, hi = need.nonzero(as_tuple=True)
            if bi.numel():
                cell = nxt[bi, ai]
                post = phys.posterior(b[bi], cell, hi, ph[bi, ai, hi])
                pv = torch.zeros_like(ph)
                pv[bi, ai, hi] = ph[bi, ai, hi] * v(post, cell, t[bi] - 1).to(ph.dtype)
                q = q + pv.sum(-1)
        out.append(torch.where(allowed, q, torch.full_like(q, float("inf"))))
    return torch.cat(out)


@torch.no_grad()
def run_episodes(
    phys: Physics,
    v: Optional[ValueFn],
    n_episodes: int,
    gen: torch.Generator,
    eps: float = 0.0,
    prune_p: float = 1e-6,
    threshold: float = 0.5,
    store: Optional[Callable[[torch.Tensor, torch.Tensor, int], None]] = None,
    terminal: float = 0.0,
    world: Optional[World] = None,
):
    """Runs ``n_episodes`` episodes in lockstep (start observation, then
    ``T`` actions), epsilon-greedy on the value. ``store(belief, pos, t)``
    sees every decision state; ``terminal`` as in :func:`q_values`;
    readings come from ``world`` when given (one of its atmospheres per
    episode), else from the belief's own kernel.
    Returns (success [E] bool, cumulative entropy
    [E], true flux index [E])."""
    k = phys.k
    dev = phys.device
    truth = torch.randint(k, (n_episodes,), generator=gen, device=dev)
    if world is None:
        def reading(pos):
            return phys.sample_hits(truth, pos, gen)
    else:
        atm = world.draw(n_episodes, gen)

        def reading(pos):
            return world.sample_hits(atm, truth, pos, gen)
    belief = phys.uniform(n_episodes)
    pos = torch.full((n_episodes,), phys.start, dtype=torch.long, device=dev)
    belief, _ = phys.update(belief, pos, reading(pos))
    cum = torch.zeros(n_episodes, dtype=torch.float64, device=dev)
    for t in range(phys.steps, 0, -1):
        if store is not None:
            store(belief, pos, t)
        steps = torch.full((n_episodes,), t, dtype=torch.long, device=dev)
        q = q_values(phys, belief, pos, steps, v, prune_p, terminal=terminal, threshold=threshold)
        action = q.argmin(1)
        if eps > 0:
            allowed = torch.isfinite(q).to(torch.float32)
            random_a = torch.multinomial(allowed, 1, generator=gen)[:, 0]
            explore = torch.rand(n_episodes, generator=gen, device=dev) < eps
            action = torch.where(explore, random_a, action)
        pos = phys.next_pos[pos, action]
        belief, _ = phys.update(belief, pos, reading(pos))
        cum += phys.entropy(belief).double()
    flux = truth // (phys.n * phys.n)
    return phys.success(belief, truth, threshold), cum, flux


def summary(success: torch.Tensor, cum: torch.Tensor, flux: torch.Tensor, n_flux: int) -> dict:
    """Success overall and per flux, and mean cumulative entropy."""
    per = [float(success[flux == f].float().mean()) if (flux == f).any() else float("nan") for f in range(n_flux)]
    return {
        "success": float(success.float().mean()),
        "success_per_flux": per,
        "cumulative_entropy": float(cum.mean()),
        "episodes": int(success.numel()),
    }
