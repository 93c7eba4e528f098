"""Retargeting a field-belief value net: the net trained on the field belief
with the atmosphere known plans on the (cell, flux) marginal of the belief
with the atmosphere as nuisance hypotheses (models/README.md)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import export as onnx_export


def retarget(model: Path, samples: Path, out: Path, command: str) -> dict:
    """Copies ``model`` (a net trained on the (cell, flux) belief of one
    atmosphere) to ``out`` for the belief ``samples`` was written with: the
    same weights and objective, that belief's signature, and check values
    recomputed on that belief's check walks. The net sees only the (cell,
    flux) marginal, which both beliefs have; the metadata keeps the
    signature it was trained for (a net retargeted before keeps its first).
    Refuses a model for another grid, flux
    list, plume, episode length or belief kind."""
    import onnx
    import onnxruntime as ort

    src = onnx.load(str(model))
    meta = json.loads(next(p.value for p in src.metadata_props if p.key == onnx_export.META_KEY))
    doc = json.loads((samples / "samples.json").read_text())
    trained_for, target = meta["signature"], doc["meta"]["signature"]
    same = ("grid_size", "fluxes", "wind_speed", "diffusivity", "lifetime", "agent_radius", "steps", "belief")
    # Nets from before the field belief carry no `belief`: theirs is the paper's.
    trained = {**trained_for, "belief": trained_for.get("belief", "paper")}
    wrong = [f"{k}: model {trained.get(k)}, samples {target.get(k)}" for k in same if trained.get(k) != target.get(k)]
    if wrong:
        raise ValueError(f"{model} cannot plan for the belief of {samples}: " + "; ".join(wrong))
    walks, inputs = doc["check"], np.load(samples / "check_inputs.npy")
    sess = ort.InferenceSession(str(model), providers=["CPUExecutionProvider"])
    steps = np.array([[float(w["steps_left"])] for w in walks], dtype=np.float32)
    values = sess.run(None, {"belief": inputs.astype(np.float32), "steps_left": steps})[0].tolist()
    meta["signature"] = target
    meta["check"] = [{"observations": w["observations"], "steps_left": w["steps_left"], "value": v}
                     for w, v in zip(walks, values)]
    # A net retargeted before keeps the signature it was trained for and
    # the commands that brought it here.
    earlier = meta["training"].get("retargeted") or {}
    meta["training"]["retargeted"] = {
        "trained_for": earlier.get("trained_for", trained_for),
        "commands": earlier.get("commands", []) + [command],
        "why": "the net sees only the (cell, flux) marginal; it was trained on the one-atmosphere field belief"
               " and plans on the marginal of the belief with the atmosphere as nuisance hypotheses",
    }
    del src.metadata_props[:]
    entry = src.metadata_props.add()
    entry.key, entry.value = onnx_export.META_KEY, json.dumps(meta)
    onnx.checker.check_model(src)
    out.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(src, str(out))
    print(f"wrote {out}")
    return meta["training"]["retargeted"]
