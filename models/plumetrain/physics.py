"""Batched Bayes updates, successors and entropies on the kernel that
``plumepilot kernel`` writes.

Shapes: a belief is ``[K]`` with ``K = Nflux*N*N`` hypotheses in the flat
order ``flux*N*N + i*N + j`` (the Rust crate's); an agent position is one
integer ``i*N + j``; actions come in the spec's order ``0: i-1, 1: i+1,
2: j-1, 3: j+1, 4: stay``.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

ACTIONS = ((-1, 0), (1, 0), (0, -1), (0, 1), (0, 0))
FINGERPRINT_QUANTUM = 1e9


def kernel_sha256(kernel: np.ndarray) -> str:
    """The Rust crate's kernel fingerprint (``valuenet::kernel_sha256``)."""
    q = np.rint(np.ascontiguousarray(kernel, dtype=np.float64) * FINGERPRINT_QUANTUM)
    return hashlib.sha256(q.astype("<i8").tobytes()).hexdigest()


@dataclass
class Physics:
    """Everything the trainer needs about one model configuration."""

    signature: dict
    n: int
    n_flux: int
    n_hits: int
    steps: int
    start: int
    likelihood: torch.Tensor  # [N*N positions, Nhits, K]
    next_pos: torch.Tensor  # [N*N, 5], -1 where the move leaves the grid
    centred_index: torch.Tensor  # [N*N, Nflux*M*M] -> index into K (K = zero pad)
    raw_to_centred: torch.Tensor  # [N*N, K] -> index into Nflux*M*M
    dtype: torch.dtype
    lik_t: torch.Tensor = None  # [K, N*N*Nhits]: likelihood, transposed for GEMMs
    lik_ln_lik_t: torch.Tensor = None  # [K, N*N*Nhits]: L ln L (0 ln 0 = 0)

    def __post_init__(self):
        if self.lik_t is not None:
            return
        flat = self.likelihood.reshape(-1, self.likelihood.shape[-1])
        self.lik_t = flat.t().contiguous()
        self.lik_ln_lik_t = torch.special.xlogy(flat, flat).t().contiguous()

    @property
    def k(self) -> int:
        return self.n_flux * self.n * self.n

    @property
    def m(self) -> int:
        return 2 * self.n - 1

    @staticmethod
    def load(folder: str | Path, dtype: torch.dtype = torch.float32) -> "Physics":
        """Reads ``kernel.npy`` and ``signature.json`` from ``folder``."""
        folder = Path(folder)
        kernel = np.load(folder / "kernel.npy")
        doc = json.loads((folder / "signature.json").read_text())
        sig = doc["signature"]
        digest = kernel_sha256(kernel)
        if digest != sig["kernel_sha256"]:
            raise ValueError(f"{folder}: kernel.npy does not match signature.json ({digest})")
        n, nf, nh = sig["grid_size"], len(sig["fluxes"]), kernel.shape[0]
        m = 2 * n - 1
        if kernel.shape != (nh, nf, m, m):
            raise ValueError(f"kernel shape {kernel.shape}, expected ({nh}, {nf}, {m}, {m})")
        si, sj = doc["start_cell"]
        # likelihood[pos, h, f, is, js] = kernel[h, f, ai - is + n-1, aj - js + n-1]
        ai = np.arange(n)[:, None, None, None]
        aj = np.arange(n)[None, :, None, None]
        s_i = np.arange(n)[None, None, :, None]
        s_j = np.arange(n)[None, None, None, :]
        di = (ai - s_i + n - 1) + 0 * aj + 0 * s_j
        dj = (aj - s_j + n - 1) + 0 * ai + 0 * s_i
        lik = kernel[:, :, di, dj]  # [h, f, ai, aj, is, js]
        lik = lik.transpose(2, 3, 0, 1, 4, 5).reshape(n * n, nh, nf * n * n)
        nxt = np.full((n * n, 5), -1, dtype=np.int64)
        for i in range(n):
            for j in range(n):
                for a, (d_i, d_j) in enumerate(ACTIONS):
                    if 0 <= i + d_i < n and 0 <= j + d_j < n:
                        nxt[i * n + j, a] = (i + d_i) * n + (j + d_j)
        k = nf * n * n
        cidx = np.full((n * n, nf * m * m), k, dtype=np.int64)
        r2c = np.zeros((n * n, k), dtype=np.int64)
        for i in range(n):
            for j in range(n):
                pos = i * n + j
                for f in range(nf):
                    for s_i2 in range(n):
                        ci = s_i2 - i + n - 1
                        for s_j2 in range(n):
                            cj = s_j2 - j + n - 1
                            c = (f * m + ci) * m + cj
                            raw = (f * n + s_i2) * n + s_j2
                            cidx[pos, c] = raw
                            r2c[pos, raw] = c
        return Physics(
            signature=sig,
            n=n,
            n_flux=nf,
            n_hits=nh,
            steps=sig["steps"],
            start=si * n + sj,
            likelihood=torch.from_numpy(lik).to(dtype),
            next_pos=torch.from_numpy(nxt),
            centred_index=torch.from_numpy(cidx),
            raw_to_centred=torch.from_numpy(r2c),
            dtype=dtype,
        )

    def to(self, device: str | torch.device) -> "Physics":
        """A copy with every table on ``device``."""
        import dataclasses

        moved = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        for key, value in moved.items():
            if isinstance(value, torch.Tensor):
                moved[key] = value.to(device)
        return Physics(**moved)

    @property
    def device(self) -> torch.device:
        return self.likelihood.device

    def uniform(self, batch: int) -> torch.Tensor:
        """``batch`` uniform priors, ``[batch, K]``."""
        return torch.full((batch, self.k), 1.0 / self.k, dtype=self.dtype, device=self.device)

    def update(self, belief: torch.Tensor, pos: torch.Tensor, hits: torch.Tensor):
        """Bayes update of ``[B, K]`` beliefs after ``hits`` at ``pos``.
        Returns (posterior, P(hits))."""
        lik = self.likelihood[pos, hits]  # [B, K]
        joint = belief * lik
        ph = joint.sum(-1)
        return joint / ph.clamp_min(1e-300 if self.dtype == torch.float64 else 1e-38)[:, None], ph

    def sample_hits(self, truth: torch.Tensor, pos: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        """One hit count per episode from the true hypotheses ``truth`` ``[B]``."""
        probs = self.likelihood[pos, :, truth]  # [B, Nhits]
        return torch.multinomial(probs.float().clamp_min(0), 1, generator=gen)[:, 0]

    def outcome_terms(self, belief: torch.Tensor, pos: torch.Tensor):
        """For every allowed move and hit value: ``P(h)`` and ``P(h) H(s'_h)``
        without forming the posteriors, from
        ``P(h) H = P(h) ln P(h) - sum_k p L (ln p + ln L)`` (three GEMMs
        over all cells, then the neighbours are picked out).

        Returns ``p_hit [B, 5, H]``, ``p_hit_entropy [B, 5, H]``,
        ``next_pos [B, 5]`` (clamped) and ``allowed [B, 5]``."""
        nxt = self.next_pos[pos]
        allowed = nxt >= 0
        nxt = torch.where(allowed, nxt, pos[:, None])
        h = self.n_hits
        plnp = torch.special.xlogy(belief, belief)
        ph_all = (belief @ self.lik_t).view(-1, self.n * self.n, h)
        a_all = (plnp @ self.lik_t + belief @ self.lik_ln_lik_t).view(-1, self.n * self.n, h)
        idx = nxt[:, :, None].expand(-1, -1, h)
        ph = ph_all.gather(1, idx)
        a = a_all.gather(1, idx)
        return ph, torch.special.xlogy(ph, ph) - a, nxt, allowed

    def posterior(self, belief: torch.Tensor, pos: torch.Tensor, hits: torch.Tensor, p_hit: torch.Tensor):
        """Posteriors of ``[S, K]`` beliefs after ``hits`` at ``pos`` given ``P(hits)``."""
        return belief * self.likelihood[pos, hits] / p_hit[:, None]

    def entropy(self, belief: torch.Tensor) -> torch.Tensor:
        """Entropy in nats of ``[..., K]`` beliefs."""
        return torch.special.entr(belief).sum(-1)

    def centred(self, belief: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        """Agent-centred ``[B, Nflux, M, M]`` tensors (the value net's input)."""
        padded = torch.cat([belief, belief.new_zeros(belief.shape[0], 1)], dim=1)
        flat = padded.gather(1, self.centred_index[pos])
        return flat.view(-1, self.n_flux, self.m, self.m)

    def mirror(self, belief: torch.Tensor, pos: torch.Tensor):
        """The crosswind mirror image ``j -> N-1-j`` (the model is symmetric)."""
        n = self.n
        b = belief.view(-1, self.n_flux, n, n).flip(-1).reshape(belief.shape)
        i, j = pos // n, pos % n
        return b, i * n + (n - 1 - j)

    def success_mass(self, belief: torch.Tensor, nxt: torch.Tensor, ph: torch.Tensor, threshold: float):
        """``P(h) * E[success | s'_h]`` for every move and hit value of
        ``[B, K]`` beliefs (``nxt [B, 5]``, ``ph [B, 5, H]``): the largest
        joint mass ``max_k p_k L_hk`` where the posterior's largest
        probability reaches ``threshold``, 0 elsewhere."""
        jmax = (belief[:, None, None, :] * self.likelihood[nxt]).amax(-1)
        return torch.where(jmax >= threshold * ph, jmax, torch.zeros_like(jmax))

    def success(self, belief: torch.Tensor, truth: torch.Tensor, threshold: float) -> torch.Tensor:
        """The spec's success criterion per episode."""
        pmax, arg = belief.max(-1)
        return (pmax >= threshold) & (arg == truth)


@dataclass
class World:
    """A world the rollouts draw their readings from that is not the
    belief's model: every atmosphere's own law, as ``plumepilot kernel
    --world`` writes it (for the field belief with sub-cell source
    hypotheses: each (V/D, intermittency, source offset within the cell)),
    one atmosphere drawn per episode with its prior and kept for the whole
    episode, so the source stays put within its cell and the atmosphere
    does not change between readings."""

    law: torch.Tensor  # [Natm, Nflux, M, M, Nhits]
    prior: torch.Tensor  # [Natm]
    n: int

    @staticmethod
    def load(folder: str | Path, phys: Physics) -> "World":
        """Reads ``world.npy`` and ``world.json``; refuses a world for
        another grid, flux list, episode length or hit range."""
        folder = Path(folder)
        doc = json.loads((folder / "world.json").read_text())
        sig = doc["signature"]
        wrong = [k for k in ("grid_size", "fluxes", "steps") if sig[k] != phys.signature[k]]
        if doc["n_hits"] != phys.n_hits:
            wrong.append(f"n_hits ({doc['n_hits']} against {phys.n_hits})")
        if wrong:
            raise ValueError(f"{folder}: a world for another configuration ({', '.join(wrong)})")
        law = np.load(folder / "world.npy")  # [h, a, f, M, M]
        prior = torch.tensor([a["prior"] for a in doc["atmospheres"]], dtype=torch.float64)
        return World(torch.from_numpy(law).float().permute(1, 2, 3, 4, 0).contiguous(), prior / prior.sum(),
                     phys.n)

    def draw(self, batch: int, gen: torch.Generator) -> torch.Tensor:
        """One atmosphere per episode, ``[batch]``."""
        return torch.multinomial(self.prior.float(), batch, replacement=True, generator=gen)

    def sample_hits(self, atm: torch.Tensor, truth: torch.Tensor, pos: torch.Tensor,
                    gen: torch.Generator) -> torch.Tensor:
        """One hit count per episode at ``pos`` from its atmosphere ``atm``
        and true hypothesis ``truth`` (flat ``flux*N*N + i*N + j``)."""
        n = self.n
        flux, src = truth // (n * n), truth % (n * n)
        di = pos // n - src // n + n - 1
        dj = pos % n - src % n + n - 1
        probs = self.law[atm, flux, di, dj]  # [B, Nhits]
        return torch.multinomial(probs.clamp_min(0), 1, generator=gen)[:, 0]
