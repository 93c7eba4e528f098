"""Model-based value iteration (the paper's Eq. 12) with a frozen target
net, a replay memory, epsilon-greedy exploration and full backups over all
actions and hit values, vectorised over parallel episodes."""

from __future__ import annotations

import copy
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
from tqdm import tqdm

from . import nets
from .physics import Physics, World
from .planning import q_values, run_episodes, summary, value_fn


@dataclass
class TrainConfig:
    """Hyper-parameters; the defaults are the ones the shipped FC net used."""

    arch: str = "fc"
    width: int = 32
    iterations: int = 4000
    episodes_per_iteration: int = 20
    memory: int = 8000
    batch: int = 128
    grad_steps: int = 12
    target_epochs: int = 1  # passes over each iteration's targets (the target net is frozen within it)
    lr: float = 3e-4
    lr_final: float = 3e-5
    entropy_input: bool = True  # FC: H(s)/ln K and t*H as extra inputs
    input_scale: float = 0.0  # the belief's factor inside the net; 0 = the number of hypotheses
    grad_clip: float = 10.0
    eps_start: float = 1.0
    eps_decay_iterations: float = 600.0
    eps_min: float = 0.01
    prune_p: float = 1e-6
    # Beyond the paper: the horizon's value is terminal_success * (1 - E[success]),
    # in nats, so the net learns to end on a posterior that meets the success
    # criterion (0 = the paper's pure cumulative entropy).
    terminal_success: float = 0.0
    success_threshold: float = 0.5
    mirror: bool = True
    # A fresh run starts from the weights of this exported model (same
    # architecture), for example to continue a shipped net under another
    # objective; "" starts from random weights.
    init_from: str = ""
    # The rollouts' (and the evaluation's) readings come from this world
    # (a folder of `plumepilot kernel --world`): one of its atmospheres per
    # episode, for example a source anywhere in its cell and an atmosphere
    # that is not the belief's; "" draws them from the belief's own kernel.
    # The Bellman targets stay the belief's.
    world_kernel: str = ""
    seed: int = 1
    eval_every: int = 250
    eval_episodes: int = 2000
    eval_seed: int = 12345
    checkpoint_every_s: float = 120.0
    threads: int = 1
    device: str = "auto"  # auto: CUDA when present, else the CPU

    def resolved_device(self) -> str:
        if self.device == "auto":
            return "cuda" if torch.cuda.is_available() else "cpu"
        return self.device

    def epsilon(self, it: int) -> float:
        return max(self.eps_start * math.exp(-it / self.eps_decay_iterations), self.eps_min)

    def learning_rate(self, it: int) -> float:
        """Cosine decay from ``lr`` to ``lr_final`` over the run."""
        frac = min(it / max(self.iterations, 1), 1.0)
        return self.lr_final + 0.5 * (self.lr - self.lr_final) * (1 + math.cos(math.pi * frac))


@dataclass
class Memory:
    """Ring buffer of decision states (belief, position, actions left)."""

    belief: torch.Tensor
    pos: torch.Tensor
    steps: torch.Tensor
    head: int = 0
    filled: int = 0

    @staticmethod
    def empty(size: int, k: int, device: torch.device) -> "Memory":
        return Memory(
            torch.zeros(size, k, device=device),
            torch.zeros(size, dtype=torch.long, device=device),
            torch.ones(size, dtype=torch.long, device=device),
        )

    def push(self, belief: torch.Tensor, pos: torch.Tensor, t: int) -> None:
        n, size = belief.shape[0], self.pos.shape[0]
        idx = (torch.arange(n, device=belief.device) + self.head) % size
        self.belief[idx] = belief.float()
        self.pos[idx] = pos
        self.steps[idx] = t
        self.head = (self.head + n) % size
        self.filled = min(self.filled + n, size)


def load_onnx_weights(net: nets.ValueNet, path: Path) -> None:
    """Copies the weights of an exported model (its ONNX initialisers, which
    the exporter names after the parameters) into ``net``; refuses a model
    whose parameters differ in name or shape."""
    import onnx
    from onnx import numpy_helper

    inits = {i.name: numpy_helper.to_array(i) for i in onnx.load(str(path)).graph.initializer}
    state = net.state_dict()
    wrong = [k for k, v in state.items() if k not in inits or tuple(inits[k].shape) != tuple(v.shape)]
    if wrong:
        raise ValueError(f"{path} does not hold this architecture's parameters: {', '.join(wrong)} differ or are missing")
    net.load_state_dict({k: torch.from_numpy(inits[k].copy()) for k in state})


@dataclass
class Run:
    """A training run's folder: checkpoint, log, config."""

    folder: Path
    cfg: TrainConfig
    phys: Physics
    net: nets.ValueNet
    target: nets.ValueNet
    opt: torch.optim.Optimizer
    memory: Memory
    gen: torch.Generator
    iteration: int = 0
    wall_s: float = 0.0
    history: list = field(default_factory=list)
    baseline: dict | None = None
    _world: World | None = None

    @property
    def world(self) -> World | None:
        """The rollouts' world (``cfg.world_kernel``), loaded on first use."""
        if self.cfg.world_kernel and self._world is None:
            self._world = World.load(self.cfg.world_kernel, self.phys)
        return self._world

    @property
    def checkpoint(self) -> Path:
        return self.folder / "checkpoint.pt"

    @staticmethod
    def create(folder: Path, cfg: TrainConfig, phys: Physics, fresh: bool = True) -> "Run":
        """A run at iteration 0; ``fresh=False`` (a checkpoint's weights
        follow) skips ``init_from``."""
        torch.manual_seed(cfg.seed)
        net = nets.build(cfg.arch, phys.n_flux, phys.m, phys.steps, cfg.width, cfg.entropy_input)
        if cfg.input_scale > 0:
            net.in_scale = cfg.input_scale
        if cfg.init_from and fresh:
            load_onnx_weights(net, Path(cfg.init_from))
        dev = phys.device
        net = net.to(dev)
        gen = torch.Generator(device=dev).manual_seed(cfg.seed)
        run = Run(folder, cfg, phys, net, copy.deepcopy(net), torch.optim.Adam(net.parameters(), lr=cfg.lr),
                  Memory.empty(cfg.memory, phys.k, dev), gen)
        return run

    @staticmethod
    def resume(folder: Path, phys: Physics, overrides: dict | None = None) -> "Run":
        """Continues a checkpoint; ``overrides`` may change the schedule's
        length, the threads, the evaluation and the target epochs."""
        state = torch.load(folder / "checkpoint.pt", weights_only=False, map_location=phys.device)
        cfg = TrainConfig(**{**TrainConfig().__dict__, **state["config"]})
        # Extending a finished run: a longer schedule, and a new learning-rate
        # range for the remaining iterations.
        allowed = {"iterations", "threads", "eval_every", "eval_episodes", "target_epochs", "checkpoint_every_s",
                   "device", "lr", "lr_final"}
        for key, value in (overrides or {}).items():
            if key in allowed:
                setattr(cfg, key, value)
        if state["signature"] != phys.signature:
            raise ValueError("the checkpoint was trained for another configuration (signature differs)")
        run = Run.create(folder, cfg, phys, fresh=False)
        run.net.load_state_dict(state["net"])
        run.target.load_state_dict(state["net"])
        run.opt.load_state_dict(state["opt"])
        m = state["memory"]
        run.memory = Memory(m["belief"], m["pos"], m["steps"], m["head"], m["filled"])
        try:
            run.gen.set_state(state["gen"].cpu())
        except RuntimeError:  # a checkpoint moved between CPU and CUDA: reseed
            run.gen.manual_seed(cfg.seed + state["iteration"])
        run.iteration, run.wall_s = state["iteration"], state["wall_s"]
        run.history, run.baseline = state["history"], state["baseline"]
        return run

    def save(self) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        m = self.memory
        state = {
            "config": asdict(self.cfg),
            "signature": self.phys.signature,
            "net": self.net.state_dict(),
            "opt": self.opt.state_dict(),
            "memory": {"belief": m.belief, "pos": m.pos, "steps": m.steps, "head": m.head, "filled": m.filled},
            "gen": self.gen.get_state(),
            "iteration": self.iteration,
            "wall_s": self.wall_s,
            "history": self.history,
            "baseline": self.baseline,
        }
        tmp = self.checkpoint.with_suffix(".tmp")
        torch.save(state, tmp)
        os.replace(tmp, self.checkpoint)

    def log(self, record: dict) -> None:
        self.history.append(record)
        with open(self.folder / "train_log.jsonl", "a") as f:
            f.write(json.dumps(record) + "\n")

    def evaluate(self, net: nets.ValueNet | None) -> dict:
        gen = torch.Generator(device=self.phys.device).manual_seed(self.cfg.eval_seed)
        v = None if net is None else value_fn(net, self.phys)
        cfg = self.cfg
        terminal = cfg.terminal_success if net is not None else 0.0
        ok, cum, flux = run_episodes(self.phys, v, cfg.eval_episodes, gen, prune_p=cfg.prune_p,
                                     threshold=cfg.success_threshold, terminal=terminal, world=self.world)
        return summary(ok, cum, flux, self.phys.n_flux)

    def targets(self, idx: torch.Tensor, v) -> torch.Tensor:
        """Bellman targets of the stored states ``idx`` under the frozen
        target net ``v`` (a :func:`value_fn`)."""
        m = self.memory
        cfg = self.cfg
        q = q_values(self.phys, m.belief[idx], m.pos[idx], m.steps[idx], v, cfg.prune_p,
                     terminal=cfg.terminal_success, threshold=cfg.success_threshold)
        return q.min(1).values

    def step(self) -> dict:
        """One iteration: new episodes, targets, gradient steps, target sync."""
        cfg, phys = self.cfg, self.phys
        eps = cfg.epsilon(self.iteration)

        def store(belief, pos, t):
            self.memory.push(belief, pos, t)
            if cfg.mirror:
                mb, mp = phys.mirror(belief, pos)
                self.memory.push(mb, mp, t)

        # The target net equals the online net here (synced at the end of
        # every iteration), so one folded copy serves the rollouts and the targets.
        v = value_fn(self.net, phys)
        run_episodes(phys, v, cfg.episodes_per_iteration, self.gen, eps=eps, prune_p=cfg.prune_p, store=store,
                     threshold=cfg.success_threshold, terminal=cfg.terminal_success, world=self.world)
        n = cfg.grad_steps * cfg.batch
        idx = torch.randint(self.memory.filled, (n,), generator=self.gen, device=phys.device)
        y = self.targets(idx, v).float()
        lr = cfg.learning_rate(self.iteration)
        for g in self.opt.param_groups:
            g["lr"] = lr
        m = self.memory
        losses = []
        for epoch in range(cfg.target_epochs):
            dev = phys.device
            order = torch.randperm(n, generator=self.gen, device=dev) if epoch else torch.arange(n, device=dev)
            for s in range(0, n, cfg.batch):
                sel = order[s : s + cfg.batch]
                losses.append(self._gradient_step(idx[sel], y[sel]))
        self.target.load_state_dict(self.net.state_dict())
        self.iteration += 1
        return {"loss": sum(losses) / len(losses), "eps": eps, "lr": lr}

    def _gradient_step(self, b: torch.Tensor, y: torch.Tensor) -> float:
        m, cfg = self.memory, self.cfg
        x = self.phys.centred(m.belief[b], m.pos[b])
        pred = self.net(x, m.steps[b][:, None].float())
        loss = torch.mean((pred - y) ** 2)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.net.parameters(), cfg.grad_clip)
        self.opt.step()
        return float(loss.detach())


def train(folder: Path, phys: Physics, cfg: TrainConfig, resume: bool, overrides: dict,
          progress: bool = True, command: str | None = None) -> Run:
    """Trains (or resumes) the run in ``folder`` up to its iteration count,
    checkpointing every ``checkpoint_every_s`` seconds and at the end. The
    physics moves to the configured device (CUDA when present)."""
    dev = (overrides.get("device") or cfg.device) if cfg else "auto"
    dev = TrainConfig(device=dev).resolved_device()
    phys = phys.to(dev)
    if resume and (folder / "checkpoint.pt").exists():
        run = Run.resume(folder, phys, overrides)
        # The log restarts from the checkpoint (records written after it would repeat).
        with open(folder / "train_log.jsonl", "w") as f:
            f.writelines(json.dumps(r) + "\n" for r in run.history)
    else:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "train_log.jsonl").unlink(missing_ok=True)
        run = Run.create(folder, cfg, phys)
    cfg = run.cfg
    torch.set_num_threads(cfg.threads)
    if command:
        run.log({"iteration": run.iteration, "command": command})
    if run.baseline is None:
        run.baseline = run.evaluate(None)
        run.log({"iteration": 0, "infotaxis": run.baseline})
    bar = tqdm(total=cfg.iterations, initial=run.iteration, disable=not progress, unit="it", smoothing=0.05)
    last_save = time.monotonic()
    t0 = time.monotonic() - run.wall_s
    while run.iteration < cfg.iterations:
        stats = run.step()
        bar.update(1)
        bar.set_postfix(loss=f"{stats['loss']:.3f}", eps=f"{stats['eps']:.3f}")
        run.wall_s = time.monotonic() - t0
        if run.iteration % cfg.eval_every == 0 or run.iteration == cfg.iterations:
            ev = run.evaluate(run.net)
            run.log({"iteration": run.iteration, "wall_s": round(run.wall_s, 1), **stats, "eval": ev})
            bar.write(f"it {run.iteration}: success {100 * ev['success']:.1f}% "
                      f"(infotaxis {100 * run.baseline['success']:.1f}%), cumulative entropy "
                      f"{ev['cumulative_entropy']:.2f} nats ({run.baseline['cumulative_entropy']:.2f})")
        if time.monotonic() - last_save > cfg.checkpoint_every_s:
            run.save()
            last_save = time.monotonic()
    bar.close()
    run.save()
    return run
