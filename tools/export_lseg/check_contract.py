#!/usr/bin/env python3
"""Checks an ONNX image encoder against the LSeg contract that `vision/lseg` relies on, through
ONNX Runtime, and its manifest against the file:

- one input `[1, 3, H, W]` float32 (RGB normalised with mean = std = 0.5), H and W any
  multiples of 32;
- one output `[1, D, H/2, W/2]` float32 (per-pixel features at stride 2), finite;
- the manifest's sha256, tensor names, [normalisation] and [lseg] table agree.

    python3 tools/export_lseg/check_contract.py models/lseg_cell/model.toml
    python3 tools/export_lseg/check_contract.py path/to/your_export/model.toml

Needs numpy and onnxruntime (the project venv: .ci/install-inference.sh). Exit 0 = conforms.
"""

import hashlib
import pathlib
import sys
import tomllib

import numpy as np
import onnxruntime


def fail(message):
    print(f"FAIL: {message}")
    sys.exit(1)


def main():
    if len(sys.argv) != 2:
        print(__doc__)
        sys.exit(2)
    manifest_path = pathlib.Path(sys.argv[1])
    manifest = tomllib.loads(manifest_path.read_text())
    model = manifest_path.parent / manifest["file"]
    digest = hashlib.sha256(model.read_bytes()).hexdigest()
    if digest != manifest["sha256"]:
        fail(f"{model}: sha256 {digest}, manifest {manifest['sha256']}")
    lseg = manifest.get("lseg") or fail("no [lseg] table")
    norm = manifest.get("normalisation") or fail("no [normalisation] table")
    if norm["mean"] != [0.5] * 3 or norm["std"] != [0.5] * 3:
        print(f"note: normalisation {norm} differs from LSeg's mean = std = 0.5")
    if lseg["stride"] != 2 or lseg["side_multiple"] != 32 or abs(lseg["temperature"] - 0.07) > 1e-9:
        print(f"note: stride {lseg['stride']}, side_multiple {lseg['side_multiple']}, temperature {lseg['temperature']} differ from LSeg's 2, 32, 0.07")
    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = 1
    session = onnxruntime.InferenceSession(str(model), options, providers=["CPUExecutionProvider"])
    inputs, outputs = session.get_inputs(), session.get_outputs()
    if len(inputs) != 1 or len(outputs) != 1:
        fail(f"{len(inputs)} inputs and {len(outputs)} outputs; the contract has one of each")
    if inputs[0].name != manifest["inputs"][0]["name"] or outputs[0].name != manifest["outputs"][0]["name"]:
        fail(f"graph tensors {inputs[0].name} -> {outputs[0].name} differ from the manifest's")
    if inputs[0].type != "tensor(float)" or outputs[0].type != "tensor(float)":
        fail(f"types {inputs[0].type} -> {outputs[0].type}, the contract is float32")
    dim = lseg["embedding_dim"]
    rng = np.random.default_rng(0)
    for h, w in [(32, 32), (256, 320), (480, 640)]:
        x = rng.uniform(-1, 1, (1, 3, h, w)).astype(np.float32)
        (y,) = session.run(None, {inputs[0].name: x})
        if y.shape != (1, dim, h // 2, w // 2):
            fail(f"input {h}x{w}: output {y.shape}, the contract says (1, {dim}, {h // 2}, {w // 2})")
        if not np.isfinite(y).all():
            fail(f"input {h}x{w}: {int((~np.isfinite(y)).sum())} non-finite outputs")
        print(f"ok: {h}x{w} -> {tuple(y.shape)}")
    print(f"{manifest['name']}: conforms to the LSeg contract (D = {dim}, text space `{lseg['text_model']}`)")


if __name__ == "__main__":
    main()
