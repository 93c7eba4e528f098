"""Parity with the Rust crate: replay the shared trajectory vectors through
this package's Bayes update and expected entropies."""

from __future__ import annotations

import json
from pathlib import Path

import torch

from .physics import Physics
from .planning import q_values


def check(kernel: Path, trajectory: Path, tol: float) -> int:
    """Returns 0 when every step agrees within ``tol`` (absolute), else 1."""
    phys = Physics.load(kernel, dtype=torch.float64)
    doc = json.loads(trajectory.read_text())
    n = phys.n
    belief = phys.uniform(1)
    worst = 0.0
    bad = []
    for k, step in enumerate(doc["steps"]):
        i, j = step["agent"]
        pos = torch.tensor([i * n + j])
        hits = torch.tensor([step["hits"]])
        belief, ph = phys.update(belief, pos, hits)
        checks = [("predictive_prob_of_hits", float(ph[0]), step["predictive_prob_of_hits"]),
                  ("posterior_entropy", float(phys.entropy(belief)[0]), step["posterior_entropy"])]
        expected = step.get("next_expected_entropy_per_action")
        if expected is not None:
            q = q_values(phys, belief, pos, torch.tensor([1]), None)[0]
            for a, e in enumerate(expected):
                if e is None:
                    checks.append((f"action {a} allowed", float(torch.isinf(q[a])), 1.0))
                else:
                    checks.append((f"expected entropy a={a}", float(q[a]), e))
        checks += _success_mass_checks(phys, belief, pos)
        for name, got, want in checks:
            err = abs(got - want)
            worst = max(worst, err)
            if err > tol:
                bad.append(f"step {k} {name}: got {got:.10g}, want {want:.10g}")
    for line in bad:
        print(line)
    print(f"parity: {len(doc['steps'])} steps, worst |diff| {worst:.2e} (tol {tol:g})")
    return 1 if bad else 0


def _success_mass_checks(phys: Physics, belief: torch.Tensor, pos: torch.Tensor) -> list:
    """The horizon's success term (``Physics.success_mass``, formed without
    posteriors) against posteriors formed one at a time."""
    ph, _, nxt, allowed = phys.outcome_terms(belief, pos)
    mass = phys.success_mass(belief, nxt, ph, 0.5)[0]
    out = []
    for a in range(nxt.shape[1]):
        if not bool(allowed[0, a]):
            continue
        for h in range(phys.n_hits):
            p = ph[0, a, h : h + 1]
            if float(p) <= 0.0:
                continue
            best = float(phys.posterior(belief, nxt[0, a : a + 1], torch.tensor([h]), p).max())
            out.append((f"success mass a={a} h={h}", float(mass[a, h]), float(p) * best if best >= 0.5 else 0.0))
    return out
