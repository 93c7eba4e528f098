"""ONNX export (legacy exporter, opset 13, dynamic batch) with the metadata
that plumepilot checks when it loads a model."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import onnx
import torch

from .nets import ValueNet
from .physics import Physics

META_KEY = "plumepilot"
FORMAT = 1


def export(net: ValueNet, phys: Physics, path: Path, training: dict, results: dict | None = None,
           objective: dict | None = None) -> dict:
    """Writes ``net`` to ``path``; returns the metadata it embedded.

    ``objective`` holds ``terminal_success_nats`` (the horizon's value is
    that times ``1 - E[success]``; 0 for the paper's objective) and the
    ``success_threshold`` it uses; the planner must add the same term.

    Interface: ``belief`` ``[B, Nflux, 2N-1, 2N-1]`` f32 (agent-centred raw
    probabilities), ``steps_left`` ``[B, 1]`` f32 (actions left after that
    belief, >= 1), output ``value`` ``[B]`` f32 in nats."""
    net = net.eval()
    x = torch.rand(2, phys.n_flux, phys.m, phys.m) / phys.k
    t = torch.tensor([[1.0], [float(phys.steps - 1)]])
    path.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            net, (x, t), str(path), dynamo=False, opset_version=13,
            input_names=["belief", "steps_left"], output_names=["value"],
            dynamic_axes={"belief": {0: "batch"}, "steps_left": {0: "batch"}, "value": {0: "batch"}},
        )
    meta = {
        "format": FORMAT,
        "check": check_points(net, phys),
        "signature": phys.signature,
        "architecture": net.describe(),
        "inputs": {
            "belief": [-1, phys.n_flux, phys.m, phys.m],
            "steps_left": [-1, 1],
        },
        "output": "value: expected sum of the posterior entropies of the remaining steps, nats"
                  " (plus terminal_success_nats * (1 - P(success)) at the horizon)",
        "objective": objective or {"terminal_success_nats": 0.0, "success_threshold": 0.5},
        "training": training,
        "results": results or {},
    }
    embed_metadata(path, meta)
    return meta


def embed_metadata(path: Path, meta: dict) -> None:
    """Writes ``meta`` into the ONNX file at ``path`` (``metadata_props``,
    the key plumepilot reads) and checks the model."""
    model = onnx.load(str(path))
    entry = model.metadata_props.add()
    entry.key, entry.value = META_KEY, json.dumps(meta)
    model.producer_name = "plumetrain"
    onnx.checker.check_model(model)
    onnx.save(model, str(path))


CHECK_MOVES = ((1, 0), (0, 1), (-1, 0), (0, -1), (0, 0))
CHECK_HITS = (0, 1, 0, 2, 1, 0)


def check_points(net: ValueNet, phys: Physics) -> list[dict]:
    """Values of the net on beliefs any implementation can rebuild: a fixed
    walk from the start cell with fixed hit counts. plumepilot's tests
    replay the observations, run the ONNX file and compare."""
    n = phys.n
    belief = phys.uniform(1).double()
    i, j = divmod(phys.start, n)
    obs, out = [], []
    lik = phys.likelihood.double()
    for k, h in enumerate(CHECK_HITS):
        if k:
            di, dj = CHECK_MOVES[(k - 1) % len(CHECK_MOVES)]
            i, j = min(max(i + di, 0), n - 1), min(max(j + dj, 0), n - 1)
        pos = torch.tensor([i * n + j])
        joint = belief * lik[pos, torch.tensor([h])]
        belief = joint / joint.sum()
        obs.append([i, j, h])
        steps_left = max(phys.steps - 1 - k, 1)
        x = phys.centred(belief.float(), pos)
        with torch.no_grad():
            v = float(net(x, torch.tensor([[float(steps_left)]]))[0])
        out.append({"observations": [list(o) for o in obs], "steps_left": steps_left, "value": v})
    return out


def check_onnxruntime(net: ValueNet, phys: Physics, path: Path, n: int = 64) -> float:
    """Largest |torch - onnxruntime| over ``n`` random inputs."""
    import onnxruntime as ort

    gen = torch.Generator().manual_seed(0)
    x = torch.rand(n, phys.n_flux, phys.m, phys.m, generator=gen)
    x = x / x.sum(dim=(1, 2, 3), keepdim=True)
    t = torch.randint(1, phys.steps, (n, 1), generator=gen).float()
    with torch.no_grad():
        ref = net(x, t).numpy()
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = sess.run(None, {"belief": x.numpy(), "steps_left": t.numpy()})[0]
    return float(np.abs(got - ref).max())
