"""Array plumbing shared by the geometry modules: numpy in -> numpy out, shape checks.

Every public geometry function computes in torch. `array_io` converts the named array arguments at the
boundary: if none of them is a `torch.Tensor`, they are converted from numpy (or array-likes) and the result
is converted back to numpy; otherwise non-tensor arguments are moved to the tensors' device. Floating arrays
(numpy or torch) are promoted to one common dtype; Python scalars, lists and tuples take that dtype and do not
take part in the promotion (so a float32 `K` with `radius_px=50.0` stays float32).
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch

from kinefuse.errors import InputError

__all__ = ["array_io", "check_tail", "check_float"]


def _to_numpy(out: Any) -> Any:
    if isinstance(out, torch.Tensor):
        return out.detach().cpu().numpy()
    if isinstance(out, tuple):
        return tuple(_to_numpy(o) for o in out)
    if isinstance(out, list):
        return [_to_numpy(o) for o in out]
    return out


def _from_numpy(value: Any, name: str, fn_name: str) -> torch.Tensor:
    try:
        a = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{fn_name}: {name} is not an array ({exc})") from exc
    if a.dtype.kind not in "biuf":
        raise InputError(f"{fn_name}: {name} must be a real numeric array, got dtype {a.dtype}")
    if a.dtype.kind == "b":
        a = a.astype(np.float64)
    if not a.dtype.isnative:
        a = a.astype(a.dtype.newbyteorder("="))
    a = np.array(a, copy=True) if not (a.flags.writeable and a.flags.c_contiguous) else a
    return torch.from_numpy(a)


def array_io(*names: str) -> Callable:
    """Decorate a torch function so that the named arguments accept numpy arrays and array-likes.

    Args:
        *names: parameter names to convert. Others are passed through unchanged.
    """

    def deco(fn: Callable) -> Callable:
        sig = inspect.signature(fn)

        @functools.wraps(fn)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            bound = sig.bind(*args, **kwargs)
            bound.apply_defaults()
            vals = {n: bound.arguments[n] for n in names if bound.arguments.get(n) is not None}
            tensors = [v for v in vals.values() if isinstance(v, torch.Tensor)]
            numpy_mode = not tensors
            device = tensors[0].device if tensors else torch.device("cpu")
            conv: dict[str, torch.Tensor] = {}
            weak: set[str] = set()
            for n, v in vals.items():
                if isinstance(v, torch.Tensor):
                    conv[n] = v
                else:
                    conv[n] = _from_numpy(v, n, fn.__name__)
                    if not isinstance(v, np.ndarray | np.generic):
                        weak.add(n)
            strong = [t.dtype for n, t in conv.items() if n not in weak and t.is_floating_point()]
            if strong:
                dtype = functools.reduce(torch.promote_types, strong)
            else:
                dtype = torch.float64 if numpy_mode else torch.get_default_dtype()
            for n, t in conv.items():
                bound.arguments[n] = t.to(device=device, dtype=dtype)
            out = fn(*bound.args, **bound.kwargs)
            return _to_numpy(out) if numpy_mode else out

        return wrapper

    return deco


def check_tail(x: torch.Tensor, tail: Sequence[int], name: str, fn_name: str) -> None:
    """Raise `InputError` unless `x` has shape `...x tail` (e.g. tail (3, 3) for `...x3x3`)."""
    tail = tuple(tail)
    if x.dim() < len(tail) or tuple(x.shape[x.dim() - len(tail) :]) != tail:
        want = "x".join(str(d) for d in tail)
        raise InputError(f"{fn_name}: {name} must have shape ...x{want}, got {tuple(x.shape)}")


def check_float(x: torch.Tensor, name: str, fn_name: str) -> None:
    """Raise `InputError` unless `x` is a floating-point tensor."""
    if not x.is_floating_point():
        raise InputError(f"{fn_name}: {name} must be floating point, got {x.dtype}")
