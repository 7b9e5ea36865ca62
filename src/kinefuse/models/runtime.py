"""ONNX Runtime for the tracker's network on the CPU.

PyTorch's eager CPU kernels carry a fixed cost per operation that dominates a refiner pass at batch 1 (a few
hundred small convolutions, matrix products and layer norms per update); ONNX Runtime runs the same graph
with less of it. `onnx_copy(model)` replaces the refiner's visual and haptic encoders and its two heads by
`OnnxModule`s, each running an exported copy of the module in an `onnxruntime.InferenceSession`: the same
function of the inputs to float32 rounding (checked at export: outputs within `MAX_EXPORT_DIFF` of
PyTorch's on an example, else the module stays in PyTorch with a warning). Everything around them stays in
PyTorch (the heads' linear outputs, the pose update, a gated model's haptic head), and so do the modules'
forward hooks (the tracker's `SignalTap` reads the visual encoder's crops and mask logits through one).
Measured in docs/benchmarks.md ("ONNX Runtime"): on the 2-core AVX2 machine the visual encoder at batch 1
takes ~3.5 ms against ~6.5 ms, the KineFuse haptic encoder ~0.5 ms against ~2.2 ms.

For inference only (no gradients, float32, CPU): `Tracker` uses it by default where it applies
(`TrackerConfig(runtime=...)`). The exported graphs are cached per process by the modules' weights, so
building many trackers of one model exports once.
"""

from __future__ import annotations

import copy
import hashlib
import importlib.util
import io
import warnings

import numpy as np
import torch
from torch import nn

__all__ = ["MAX_EXPORT_DIFF", "OnnxModule", "onnx_available", "onnx_copy"]

OPSET = 17
MAX_EXPORT_DIFF = 1e-3  # largest |ONNX Runtime - PyTorch| output accepted at export (float32 rounding: ~1e-5)
_GRAPHS: dict[str, bytes] = {}  # exported graphs by weights and input shapes (this process)


def onnx_available() -> bool:
    """Whether `onnx` (the exporter's) and `onnxruntime` are installed."""
    return all(importlib.util.find_spec(name) is not None for name in ("onnx", "onnxruntime"))


def _digest(module: nn.Module, example: tuple[torch.Tensor, ...]) -> str:
    h = hashlib.sha256(type(module).__qualname__.encode())
    for name, t in module.state_dict().items():
        h.update(name.encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    for x in example:
        h.update(str(tuple(x.shape)).encode())
    return h.hexdigest()


def _flat(out) -> list[torch.Tensor | None]:
    return list(out) if isinstance(out, tuple) else [out]


class OnnxModule(nn.Module):
    """`module` run by ONNX Runtime: forward(*tensors) returns what the module returns (a tensor, or a tuple
    whose None entries stay None), as float32 CPU tensors; with a keyword option set (need_weights=True) the
    PyTorch module answers. The first dimension of every input and output may vary (the batch). The original
    module is kept as `torch_module`, for its attributes.

    Raises:
        RuntimeError: the export failed or its outputs differ from PyTorch's by more than
            `MAX_EXPORT_DIFF` on `example` (`onnx_copy` catches it and keeps the module in PyTorch).
    """

    def __init__(self, module: nn.Module, example: tuple[torch.Tensor, ...], threads: int | None = None):
        super().__init__()
        import onnxruntime as ort

        self.torch_module = module.eval()
        with torch.no_grad():
            ref = _flat(module(*example))
        self._none = [o is None for o in ref]
        ref = [o for o in ref if o is not None]
        names = [f"x{i}" for i in range(len(example))]
        outs = [f"y{i}" for i in range(len(ref))]
        key = _digest(module, example)
        if key not in _GRAPHS:
            f = io.BytesIO()
            with warnings.catch_warnings():  # the TorchScript exporter's deprecation notice
                warnings.simplefilter("ignore")
                torch.onnx.export(
                    module,
                    example,
                    f,
                    dynamo=False,
                    opset_version=OPSET,
                    input_names=names,
                    output_names=outs,
                    dynamic_axes={n: {0: "batch"} for n in names + outs},
                )
            _GRAPHS[key] = f.getvalue()
        options = ort.SessionOptions()
        options.intra_op_num_threads = int(threads or torch.get_num_threads())
        options.inter_op_num_threads = 1
        # no spinning between runs: the PyTorch ops around them need the cores
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        self._session = ort.InferenceSession(_GRAPHS[key], options, providers=["CPUExecutionProvider"])
        self._names = names
        got = self._run(example)
        diff = max(float((a - b).abs().max()) for a, b in zip(got, ref, strict=True))
        if not diff <= MAX_EXPORT_DIFF:
            raise RuntimeError(f"{type(module).__name__}: ONNX Runtime differs from PyTorch by {diff:.2e}")

    def __deepcopy__(self, memo):
        """A copy is of the PyTorch module (a session cannot be copied); `onnx_copy` wraps it again."""
        return copy.deepcopy(self.torch_module, memo)

    def __getattr__(self, name: str):
        try:
            return super().__getattr__(name)
        except AttributeError:  # the original's attributes (n_tokens, crop_px, ...)
            return getattr(super().__getattr__("torch_module"), name)

    def _run(self, inputs) -> list[torch.Tensor]:
        feed = {
            n: x.detach().to("cpu", torch.float32).contiguous().numpy()
            for n, x in zip(self._names, inputs, strict=True)
        }
        return [torch.from_numpy(np.asarray(y)) for y in self._session.run(None, feed)]

    def forward(self, *inputs: torch.Tensor, **options):
        if any(options.values()):  # e.g. need_weights=True: not in the exported graph
            return self.torch_module(*inputs, **options)
        got = iter(self._run(inputs))
        out = [None if none else next(got) for none in self._none]
        return tuple(out) if len(out) > 1 else out[0]


def onnx_copy(model, threads: int | None = None):
    """`model` (a Refiner in eval mode on the CPU, e.g. its `inference_copy`) with its visual encoder, haptic
    encoder and translation and rotation heads run by ONNX Runtime, in place; returns it. A module whose
    export fails or disagrees stays in PyTorch (a RuntimeWarning names it)."""
    cfg = model.cfg
    g = torch.Generator().manual_seed(0)
    S = cfg.crop_px
    parts = [("visual", (torch.rand(1, 6, S, S, generator=g), torch.rand(1, 6, S, S, generator=g)))]
    if model.haptic is not None:
        parts.append(("haptic", (torch.randn(1, cfg.n_joints, cfg.tau, cfg.n_channels, generator=g),)))
    z = torch.randn(1, model.n_visual_tokens + model.n_haptic_tokens, cfg.dim, generator=g)
    parts += [("trans_head", (z,)), ("rot_head", (z,))]
    for name, example in parts:
        try:
            setattr(model, name, OnnxModule(getattr(model, name), example, threads))
        except Exception as e:  # noqa: BLE001 - any exporter or runtime failure: keep PyTorch
            warnings.warn(f"the refiner's {name} stays in PyTorch: {e}", RuntimeWarning, stacklevel=2)
    return model
