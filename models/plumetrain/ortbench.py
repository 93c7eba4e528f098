"""Times onnxruntime (one thread) on the successors ``plumepilot netbench``
wrote, for its tract-vs-onnxruntime ratio. Prints one JSON line."""

from __future__ import annotations

import json
import sys
import time

import numpy as np
import onnxruntime as ort


def main(model: str, inputs: str, steps: str, repeats: int) -> None:
    x = np.load(inputs).astype(np.float32)
    t = np.load(steps).astype(np.float32).reshape(-1, 1)
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    sess = ort.InferenceSession(model, sess_options=opts, providers=["CPUExecutionProvider"])
    out = {"successors": int(x.shape[0]), "onnxruntime": ort.__version__}
    for name, fn in [
        ("one_batch", lambda: sess.run(None, {"belief": x, "steps_left": t})),
        ("batch_1", lambda: [sess.run(None, {"belief": x[k : k + 1], "steps_left": t[k : k + 1]}) for k in range(len(x))]),
    ]:
        fn()
        samples = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            samples.append(time.perf_counter() - t0)
        out[f"{name}_median_ms"] = 1e3 * float(np.median(samples))
    out["values"] = sess.run(None, {"belief": x, "steps_left": t})[0][:4].tolist()
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]))
