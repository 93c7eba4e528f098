"""The stop-rule value net (``plumepilot`` ``src/valuenet/stopnet.rs``).

A fully convolutional net fitted to the cost to go of episodes that
``plumepilot eval --stop --samples DIR`` flew: the moves still flown plus
the cost of how the survey ended (sure and right 0, sure and wrong and out of
budget as the samples' ``stop_objective`` says). Its input,
``maps [B, 6, 2N-1, 2N-1]`` for any grid size ``N``, is centred on the cell
the last move was chosen from (so that the five moves of one decision share
one window):

0. the cell's posterior mass times ``mass_scale`` (0 off the grid);
1. 1 on the grid, 0 off it;
2. the stop statistic (the mass within the rule's radius of the estimate);
3. the moves left in the budget over ``steps_scale``;
4. 1 at the drone's cell after the move;
5. the belief's joint entropy (source, flux and atmosphere, nats) over
   ``entropy_scale``;

and its output ``value [B]`` is in moves. Two architectures read it:

- ``fcn``: convolutions, two of stride 2, then the spatial mean and maximum
  of each channel and two linear layers;
- ``summary``: two statistics of the belief read from the maps in the
  graph, the cell mass's entropy (where the source is) and the joint
  entropy (source, flux and atmosphere), each less ``ln(N*N)`` of the
  running grid (counted off the on-grid mask: what the readings have
  taught, on one scale for every grid size), and the moves left, through a
  small MLP whose value can only rise with either entropy (non-negative
  weights on their paths), so that a decision's lookahead always prefers
  what it expects to teach; the moves left enter every layer freely (they
  are the same for every move of one decision). The stop statistic is left
  out on purpose: given it, the fit leaned on it and the planner went
  greedily for the nearest mode (models/README.md).

Either runs the same weights on every grid size.
"""

from __future__ import annotations

import json
import time
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .export import embed_metadata

FORMAT = 1
CHANNELS = 6
#: The objective's scale of channel 5 where its metadata predates it.
ENTROPY_SCALE = 10.0
#: The net's output is this times its last layer (targets are of this order).
VALUE_SCALE = 100.0


def features(mass: np.ndarray, cell: np.ndarray, centre: np.ndarray, stat: np.ndarray, left: np.ndarray,
             entropy: np.ndarray, obj: dict) -> np.ndarray:
    """The inputs ``[S, 6, 2N-1, 2N-1]`` of compact samples (``mass [S, N, N]``)."""
    s_count, n, _ = mass.shape
    m = 2 * n - 1
    out = np.zeros((s_count, CHANNELS, m, m), dtype=np.float32)
    out[:, 2] = stat.astype(np.float32)[:, None, None]
    out[:, 3] = (left / obj["steps_scale"]).astype(np.float32)[:, None, None]
    out[:, 5] = (entropy / obj.get("entropy_scale", ENTROPY_SCALE)).astype(np.float32)[:, None, None]
    for k in range(s_count):
        a0, b0 = n - 1 - int(centre[k, 0]), n - 1 - int(centre[k, 1])
        out[k, 0, a0:a0 + n, b0:b0 + n] = mass[k] * obj["mass_scale"]
        out[k, 1, a0:a0 + n, b0:b0 + n] = 1.0
        out[k, 4, a0 + int(cell[k, 0]), b0 + int(cell[k, 1])] = 1.0
    return out


class SummaryNet(nn.Module):
    """A value monotone in the belief's statistics (module docstring)."""

    def __init__(self, mass_scale: float, entropy_scale: float = ENTROPY_SCALE, hidden: int = 16):
        super().__init__()
        self.mass_scale, self.entropy_scale, self.hidden = float(mass_scale), float(entropy_scale), hidden
        h = hidden
        self.w1 = nn.Parameter(torch.rand(2, h) * 0.5)
        self.l1 = nn.Parameter(torch.randn(1, h))
        self.b1 = nn.Parameter(torch.zeros(h))
        self.w2 = nn.Parameter(torch.rand(h, h) * 0.3)
        self.l2 = nn.Parameter(torch.randn(1, h))
        self.b2 = nn.Parameter(torch.zeros(h))
        self.w3 = nn.Parameter(torch.rand(h, 1) * 0.3)
        self.b3 = nn.Parameter(torch.zeros(1))

    def forward(self, maps: torch.Tensor) -> torch.Tensor:
        m = maps[:, 0] / self.mass_scale
        ln_cells = torch.log(maps[:, 1].sum(dim=(1, 2)))
        entropy = (-(m * torch.log(m + 1e-12)).sum(dim=(1, 2)) - ln_cells) / 5.0
        left = maps[:, 3].mean(dim=(1, 2))[:, None]
        joint = maps[:, 5].mean(dim=(1, 2)) - ln_cells / self.entropy_scale
        # Each column rises as the belief knows less.
        u = torch.stack([entropy, joint], dim=1)
        x = torch.tanh(u @ self.w1.abs() + left @ self.l1 + self.b1)
        x = torch.tanh(x @ self.w2.abs() + left @ self.l2 + self.b2)
        return (x @ self.w3.abs() + self.b3).squeeze(1) * VALUE_SCALE

    def describe(self) -> dict:
        return {
            "arch": "summary",
            "layers": f"cell and joint entropy less ln(N*N) from the maps, moves left; tanh MLP"
                      f" 2->{self.hidden}->{self.hidden}->1 monotone in the statistics, x{VALUE_SCALE:g}",
            "parameters": sum(p.numel() for p in self.parameters()),
        }


class StopNet(nn.Module):
    """Convolutions (3x3, the 2nd and 4th of stride 2), spatial mean and
    max, two linear layers."""

    def __init__(self, width: int = 16, hidden: int = 32):
        super().__init__()
        self.width, self.hidden = width, hidden
        w = width
        self.convs = nn.Sequential(
            nn.Conv2d(CHANNELS, w, 3, padding=1), nn.ReLU(),
            nn.Conv2d(w, w, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(w, w, 3, padding=1), nn.ReLU(),
            nn.Conv2d(w, w, 3, stride=2, padding=1), nn.ReLU(),
        )
        self.head = nn.Sequential(nn.Linear(2 * w, hidden), nn.ReLU(), nn.Linear(hidden, 1))

    def forward(self, maps: torch.Tensor) -> torch.Tensor:
        x = self.convs(maps)
        pooled = torch.cat([x.mean(dim=(2, 3)), x.amax(dim=(2, 3))], dim=1)
        return self.head(pooled).squeeze(1) * VALUE_SCALE

    def describe(self) -> dict:
        return {
            "arch": "fcn",
            "layers": f"conv3x3({CHANNELS}->{self.width}), conv3x3/2, conv3x3, conv3x3/2 ({self.width} filters, ReLU),"
                      f" spatial mean and max, linear {2 * self.width}->{self.hidden} ReLU, linear -> 1, x{VALUE_SCALE:g}",
            "parameters": sum(p.numel() for p in self.parameters()),
        }


#: The arrays of a sample the inputs are made of.
SAMPLE_KEYS = ("cell_mass", "cell", "centre", "position_p", "steps_left", "entropy")


def load(dirs: list[Path]) -> tuple[dict, dict, dict]:
    """The samples of every folder (episodes renumbered), the first folder's
    metadata and its check walks (every folder must share the signature)."""
    arrays: dict[str, list[np.ndarray]] = {}
    meta = check = None
    offset = 0
    for d in dirs:
        doc = json.loads((d / "samples.json").read_text())
        if meta is None:
            meta, check = doc["meta"], doc
            check["arrays"] = {k: np.load(d / f"check_{k}.npy") for k in SAMPLE_KEYS}
            check["maps"] = np.load(d / "check_maps.npy")
        elif doc["meta"]["signature"] != meta["signature"] or doc["meta"]["stop_objective"] != meta["stop_objective"]:
            raise SystemExit(f"{d}: samples of another configuration or objective than {dirs[0]}")
        for k in SAMPLE_KEYS + ("cost_to_go", "episode"):
            a = np.load(d / f"{k}.npy")
            if k == "episode":
                a = a + offset
            arrays.setdefault(k, []).append(a)
        offset = int(arrays["episode"][-1].max()) + 1 if len(arrays["episode"][-1]) else offset
    return {k: np.concatenate(v) for k, v in arrays.items()}, meta, check


def lambda_returns(values: np.ndarray, cost: np.ndarray, nxt: np.ndarray, move_cost: float, lam: float) -> np.ndarray:
    """TD(lambda) targets: ``G_k = move_cost + (1 - lam) V_{k+1} + lam G_{k+1}``
    along each survey, and at its last decision the survey's own end
    (``cost[k]``: the last move plus the end's cost). ``lam = 1`` gives each
    survey's own cost to go; lower values lean on the net's values of the
    next beliefs, which vary far less than where one survey's readings fell."""
    g = cost.astype(np.float64).copy()
    for k in range(len(g) - 1, -1, -1):
        j = nxt[k]
        if j >= 0:
            g[k] = move_cost + (1.0 - lam) * values[j] + lam * g[j]
    return g.astype(np.float32)


def fit(dirs: list[Path], out: Path, *, width: int, epochs: int, lr: float, batch: int, seed: int,
        command: str, init: Path | None = None, td_lambda: float = 1.0, loss: str = "mse",
        arch: str = "summary") -> dict:
    """Fits a net to the samples of ``dirs`` (to TD(``td_lambda``) targets,
    recomputed each epoch; 1: each survey's own cost to go), exports it to
    ``out``; returns the training record.

    ``loss`` is ``"mse"`` (the net estimates the mean cost to go, which is
    what a decision's expectation needs; a survey's cost is bimodal, sure
    soon or out of budget) or ``"huber"`` (smooth L1 of beta 0.1 on the
    targets over ``VALUE_SCALE``: close to the median, the first nets')."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    data, meta, check = load(dirs)
    obj = meta["stop_objective"]
    # The trainer's layout must be the daemon's, to the last bit of a float.
    c = check["arrays"]
    mine = features(c["cell_mass"], c["cell"], c["centre"], c["position_p"], c["steps_left"], c["entropy"], obj)
    if mine.shape != check["maps"].shape or np.abs(mine - check["maps"]).max() > 1e-5:
        raise SystemExit("the trainer's input layout differs from plumepilot's (check_maps.npy)")
    episodes = np.unique(data["episode"])
    held = rng.choice(episodes, size=max(1, len(episodes) // 10), replace=False)
    val = np.isin(data["episode"], held)
    train_idx, val_idx = np.flatnonzero(~val), np.flatnonzero(val)
    net = (SummaryNet(obj["mass_scale"], obj.get("entropy_scale", ENTROPY_SCALE)) if arch == "summary"
           else StopNet(width))
    if init is not None:
        net.load_state_dict(torch.load(init))
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    steps_total = epochs * max(1, len(train_idx) // batch)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps_total, eta_min=lr / 20)
    n = data["cell_mass"].shape[1]

    def batch_of(idx: np.ndarray, mirror: bool) -> tuple[torch.Tensor, torch.Tensor]:
        mass, cell, centre = data["cell_mass"][idx], data["cell"][idx].copy(), data["centre"][idx].copy()
        if mirror:
            # Crosswind mirror image (j -> N-1-j): the model is symmetric.
            flip = rng.random(len(idx)) < 0.5
            mass = np.where(flip[:, None, None], mass[:, :, ::-1], mass)
            cell[flip, 1] = n - 1 - cell[flip, 1]
            centre[flip, 1] = n - 1 - centre[flip, 1]
        x = features(mass, cell, centre, data["position_p"][idx], data["steps_left"][idx], data["entropy"][idx], obj)
        return torch.from_numpy(x), torch.from_numpy(targets[idx])

    # The next decision of the same survey, -1 at its last.
    ep, left = data["episode"], data["steps_left"]
    nxt = np.full(len(ep), -1, dtype=np.int64)
    same = (ep[1:] == ep[:-1]) & (left[1:] == left[:-1] - 1)
    nxt[:-1][same] = np.flatnonzero(same) + 1
    targets = data["cost_to_go"].astype(np.float32)

    def all_values() -> np.ndarray:
        net.eval()
        out_v = np.empty(len(ep), dtype=np.float32)
        with torch.no_grad():
            for k in range(0, len(ep), 2048):
                idx = np.arange(k, min(k + 2048, len(ep)))
                out_v[idx] = net(batch_of(idx, False)[0]).numpy()
        net.train()
        return out_v

    def val_loss() -> float:
        net.eval()
        with torch.no_grad():
            total = 0.0
            for k in range(0, len(val_idx), 1024):
                idx = val_idx[k:k + 1024]
                x, _ = batch_of(idx, False)
                y = torch.from_numpy(data["cost_to_go"][idx].astype(np.float32))
                total += float(((net(x) - y) ** 2).sum())
        net.train()
        return (total / max(1, len(val_idx))) ** 0.5

    t0 = time.time()
    log = []
    base = float(np.std(data["cost_to_go"][val_idx]))
    for epoch in range(epochs):
        if td_lambda < 1.0 and (epoch > 0 or init is not None):
            targets = lambda_returns(all_values(), data["cost_to_go"], nxt, obj["move_cost"], td_lambda)
        order = rng.permutation(train_idx)
        losses = []
        for k in range(0, len(order) - batch + 1, batch):
            x, y = batch_of(order[k:k + batch], True)
            if loss == "mse":
                err = nn.functional.mse_loss(net(x) / VALUE_SCALE, y / VALUE_SCALE)
            else:
                err = nn.functional.smooth_l1_loss(net(x) / VALUE_SCALE, y / VALUE_SCALE, beta=0.1)
            opt.zero_grad()
            err.backward()
            opt.step()
            sched.step()
            losses.append(err.item())
        rmse = val_loss()
        log.append({"epoch": epoch + 1, "train_loss": float(np.mean(losses)), "val_rmse": rmse})
        print(f"epoch {epoch + 1}/{epochs}  train {np.mean(losses):.4f}  val rmse {rmse:.1f} moves"
              f" (std of the targets {base:.1f})  {time.time() - t0:.0f} s", flush=True)
    record = {
        "command": command,
        "samples": [str(d) for d in dirs],
        "sample_policies": sorted({json.loads((d / "samples.json").read_text())["meta"]["policy"] for d in dirs}),
        "samples_count": int(len(data["cost_to_go"])),
        "episodes": int(len(episodes)),
        "epochs": epochs, "lr": lr, "batch": batch, "seed": seed, "td_lambda": td_lambda, "loss": loss, "arch": arch,
        "wall_s": round(time.time() - t0, 1),
        "val_rmse_moves": log[-1]["val_rmse"] if log else None,
        "val_target_std_moves": base,
        "log": log,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(net.state_dict(), out.with_suffix(".pt"))
    export(net, meta, check, out, record)
    return record


def export(net: nn.Module, meta: dict, check: dict, path: Path, training: dict) -> dict:
    """Writes ``net`` to ``path`` with its metadata (dynamic batch and grid
    size) and checks onnxruntime against PyTorch on three grid sizes."""
    net = net.eval()
    with torch.no_grad():
        values = net(torch.from_numpy(check["maps"])).numpy()
    checks = [{"observations": w["observations"], "steps_left": w["steps_left"], "value": float(v)}
              for w, v in zip(check["check"], values)]
    x = torch.from_numpy(check["maps"][:2])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(net, (x,), str(path), dynamo=False, opset_version=13, input_names=["maps"],
                          output_names=["value"],
                          dynamic_axes={"maps": {0: "batch", 2: "side", 3: "side"}, "value": {0: "batch"}})
    doc = {
        "format": FORMAT,
        "signature": meta["signature"],
        "belief": meta["belief"],
        "architecture": net.describe(),
        "stop_objective": meta["stop_objective"],
        "inputs": {"maps": [-1, CHANNELS, "2N-1", "2N-1"]},
        "output": "value: the survey's cost to go under the stop rule, moves",
        "training": training,
        "results": {},
        "check": checks,
    }
    embed_metadata(path, doc)
    import onnxruntime as ort

    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    worst = 0.0
    for n in (11, 21, 41):
        m = 2 * n - 1
        xs = np.random.default_rng(n).random((3, CHANNELS, m, m), dtype=np.float32)
        with torch.no_grad():
            want = net(torch.from_numpy(xs)).numpy()
        got = sess.run(None, {"maps": xs})[0]
        worst = max(worst, float(np.abs(got - want).max() / max(1.0, np.abs(want).max())))
    if worst > 1e-4:
        raise SystemExit(f"onnxruntime differs from PyTorch by {worst:.2e} (relative)")
    print(f"wrote {path} ({net.describe()['parameters']} parameters; onnxruntime against PyTorch on 11/21/41:"
          f" {worst:.1e} relative)")
    return doc
