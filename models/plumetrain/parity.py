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
        for name, got, want in checks:
            err = abs(got - want)
            worst = max(worst, err)
            if err > tol:
                bad.append(f"step {k} {name}: got {got:.10g}, want {want:.10g}")
    for line in bad:
        print(line)
    print(f"parity: {len(doc['steps'])} steps, worst |diff| {worst:.2e} (tol {tol:g})")
    return 1 if bad else 0
