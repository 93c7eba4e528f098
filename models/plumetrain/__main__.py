"""Command line: ``python -m plumetrain {train,export,evaluate,parity,retarget,stopnet}``."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from dataclasses import asdict, fields
from pathlib import Path

import torch

from . import export as onnx_export
from .physics import Physics
from .train import Run, TrainConfig, train


def _add_train_flags(p: argparse.ArgumentParser) -> None:
    for f in fields(TrainConfig):
        flag = "--" + f.name.replace("_", "-")
        if f.type in ("bool", bool):
            p.add_argument(flag, type=lambda s: s.lower() in ("1", "true", "yes"), default=None, metavar="BOOL")
        else:
            kind = {"int": int, "float": float, "str": str}[f.type if isinstance(f.type, str) else f.type.__name__]
            p.add_argument(flag, type=kind, default=None)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="plumetrain", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)

    t = sub.add_parser("train", help="train (or --resume) a value net")
    t.add_argument("--kernel", type=Path, required=True, help="folder written by `plumepilot kernel`")
    t.add_argument("--run", type=Path, required=True, help="run folder (checkpoint, log)")
    t.add_argument("--resume", action="store_true", help="continue the run's checkpoint if there is one")
    t.add_argument("--export", type=Path, help="write the final model here (.onnx)")
    t.add_argument("--no-progress", action="store_true")
    _add_train_flags(t)

    e = sub.add_parser("export", help="export a run's checkpoint to ONNX")
    e.add_argument("--kernel", type=Path, required=True)
    e.add_argument("--run", type=Path, required=True)
    e.add_argument("--out", type=Path, required=True)
    e.add_argument("--results", type=Path, help="JSON report of `plumepilot eval` to embed")
    e.add_argument("--training-command", action="append", default=[],
                   help="the command(s) that trained the run, for the metadata (default: as logged)")

    v = sub.add_parser("evaluate", help="quick vectorised evaluation of a run against infotaxis")
    v.add_argument("--kernel", type=Path, required=True)
    v.add_argument("--run", type=Path)
    v.add_argument("--episodes", type=int, default=2000)
    v.add_argument("--seed", type=int, default=7)

    par = sub.add_parser("parity", help="check the Bayes update and expected entropies on a trajectory")
    par.add_argument("--kernel", type=Path, required=True)
    par.add_argument("--trajectory", type=Path, required=True)
    par.add_argument("--tol", type=float, default=1e-8)

    rt = sub.add_parser("retarget", help="copy a one-atmosphere field net to the belief of an `eval --samples` folder")
    rt.add_argument("model", type=Path)
    rt.add_argument("--samples", type=Path, required=True, help="a folder written by `plumepilot eval --samples`")
    rt.add_argument("--out", type=Path, required=True)

    st = sub.add_parser("stopnet", help="fit the stop-rule net to `plumepilot eval --stop --samples` folders")
    st.add_argument("samples", type=Path, nargs="+", help="folders written by `plumepilot eval --stop --samples`")
    st.add_argument("--out", type=Path, required=True, help="the ONNX file to write (its weights beside it, .pt)")
    st.add_argument("--width", type=int, default=16)
    st.add_argument("--epochs", type=int, default=12)
    st.add_argument("--lr", type=float, default=2e-3)
    st.add_argument("--batch", type=int, default=256)
    st.add_argument("--seed", type=int, default=1)
    st.add_argument("--threads", type=int, default=2)
    st.add_argument("--init", type=Path, help="start from these weights (.pt)")
    st.add_argument("--td-lambda", type=float, default=1.0,
                    help="TD(lambda) targets, recomputed each epoch (1: each survey's own cost to go)")
    st.add_argument("--arch", choices=("summary", "fcn"), default="summary",
                    help="summary: a monotone MLP of the belief's statistics; fcn: convolutions of the maps")
    st.add_argument("--loss", choices=("mse", "huber"), default="mse",
                    help="mse: the mean cost to go (what a decision needs); huber: close to its median")

    args = ap.parse_args(argv)
    if args.cmd == "stopnet":
        from .stopnet import fit

        torch.set_num_threads(args.threads)
        command = "python -m plumetrain " + " ".join(shlex.quote(a) for a in sys.argv[1:])
        fit(args.samples, args.out, width=args.width, epochs=args.epochs, lr=args.lr, batch=args.batch,
            seed=args.seed, command=command, init=args.init, td_lambda=args.td_lambda,
            loss=args.loss, arch=args.arch)
        return 0
    if args.cmd == "retarget":
        from .retarget import retarget

        command = "python -m plumetrain " + " ".join(shlex.quote(a) for a in sys.argv[1:])
        retarget(args.model, args.samples, args.out, command)
        return 0
    if args.cmd == "train":
        phys = Physics.load(args.kernel)
        overrides = {f.name: getattr(args, f.name) for f in fields(TrainConfig) if getattr(args, f.name) is not None}
        cfg = TrainConfig(**overrides)
        run = train(args.run, phys, cfg, args.resume, overrides, progress=not args.no_progress,
                    command="python -m plumetrain " + " ".join(shlex.quote(a) for a in sys.argv[1:]))
        if args.export:
            _export(run, phys, args.export, None)
        return 0
    if args.cmd == "export":
        phys = Physics.load(args.kernel)
        run = Run.resume(args.run, phys)
        results = json.loads(args.results.read_text()) if args.results else None
        _export(run, phys, args.out, results, args.training_command)
        return 0
    if args.cmd == "evaluate":
        phys = Physics.load(args.kernel)
        run = Run.resume(args.run, phys) if args.run else None
        gen_seed = args.seed
        from .planning import run_episodes, summary, value_fn

        for name, net in [("infotaxis", None)] + ([("value-net", run.net)] if run else []):
            gen = torch.Generator().manual_seed(gen_seed)
            v = None if net is None else value_fn(net, phys)
            terminal = run.cfg.terminal_success if net is not None else 0.0
            ok, cum, flux = run_episodes(phys, v, args.episodes, gen, terminal=terminal)
            print(json.dumps({"policy": name, **summary(ok, cum, flux, phys.n_flux)}))
        return 0
    if args.cmd == "parity":
        from .parity import check

        return check(args.kernel, args.trajectory, args.tol)
    return 2


def _export(run: Run, phys: Physics, out: Path, results: dict | None, commands: list[str] | None = None) -> None:
    run.net = run.net.cpu()
    last = next((h["eval"] for h in reversed(run.history) if "eval" in h), None)
    logged = [h["command"] for h in run.history if "command" in h]
    training = {
        "commands": commands or logged or ["python -m plumetrain " + " ".join(shlex.quote(a) for a in sys.argv[1:])],
        "config": asdict(run.cfg),
        "iterations": run.iteration,
        "wall_s": round(run.wall_s, 1),
        "torch": torch.__version__,
        "python_eval": last,
        "python_eval_infotaxis": run.baseline,
    }
    objective = {"terminal_success_nats": run.cfg.terminal_success, "success_threshold": run.cfg.success_threshold}
    onnx_export.export(run.net, phys, out, training, results, objective)
    err = onnx_export.check_onnxruntime(run.net, phys, out)
    print(f"wrote {out} (onnxruntime vs torch max |diff| {err:.2e})")
    if err > 1e-3:
        raise SystemExit(f"exported model disagrees with torch by {err}")


if __name__ == "__main__":
    try:
        sys.exit(main())
    except ValueError as e:  # bad input (a checkpoint or model for something else): one line, no traceback
        print(f"plumetrain: error: {e}", file=sys.stderr)
        sys.exit(2)
