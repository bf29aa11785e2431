"""Adam on SAC's hot path: torch's fused kernel, and its step without ``Optimizer.step``'s per-call Python.

``Optimizer.step`` wraps every call in a profiler mark and hook loops and walks the parameters to
build the kernel's lists; for the small networks of SAC and q that Python costs as much as the fused
kernel itself (docs/development.md). :func:`step` calls torch's functional Adam
(``torch.optim.adam.adam``, the function ``Adam.step`` calls) with the optimizer's own state tensors
and settings when nothing else is in play, and ``optimizer.step()`` otherwise.
"""

import inspect
import sys
from typing import Any, Dict, List, Optional, Tuple, TypeVar

import torch as th
from torch.optim import adam as torch_adam
from torch.optim import optimizer as torch_optimizer

OptimizerType = TypeVar("OptimizerType", bound=th.optim.Optimizer)


def fused_adam(optimizer: OptimizerType) -> OptimizerType:
    """``optimizer`` rebuilt as fused Adam (same class, parameter groups and settings) when it is a fresh
    ``Adam``/``AdamW`` on CPU or CUDA floating-point parameters; otherwise ``optimizer`` itself."""
    if type(optimizer) not in (th.optim.Adam, th.optim.AdamW) or optimizer.state:
        return optimizer
    if any(group.get("differentiable") for group in optimizer.param_groups):  # fused Adam refuses it
        return optimizer
    params = [p for group in optimizer.param_groups for p in group["params"]]
    if not params or not all(p.device.type in ("cpu", "cuda") and p.is_floating_point() for p in params):
        return optimizer
    accepted = inspect.signature(type(optimizer).__init__).parameters  # AdamW takes no decoupled_weight_decay
    defaults: Dict[str, Any] = {key: value for key, value in optimizer.defaults.items() if key in accepted}
    groups = [{**group, "fused": True, "foreach": None} for group in optimizer.param_groups]
    defaults.update(fused=True, foreach=None)
    return type(optimizer)(groups, **defaults)


def keep_fused(optimizer: th.optim.Optimizer) -> None:
    """After ``load_state_dict``: the parameter groups of an optimizer built fused (its defaults say so)
    fused again, since the saved groups (SB3's, or an earlier release's) replace them with ``fused=None``."""
    if optimizer.defaults.get("fused"):
        for group in optimizer.param_groups:
            group["fused"], group["foreach"] = True, None


def zero_grad(optimizer: th.optim.Optimizer) -> None:
    """``optimizer.zero_grad(set_to_none=True)`` without its profiler mark: every gradient becomes ``None``."""
    for group in optimizer.param_groups:
        for param in group["params"]:
            param.grad = None


def step(optimizer: th.optim.Optimizer) -> None:
    """``optimizer.step()``; for a fused ``th.optim.Adam`` with no hooks, no gradient scaler and the state of
    every parameter with a gradient already made (its first step goes through ``step()``), the same
    functional call ``Adam.step`` makes, with the same tensors and settings (tests/test_optimizers.py)."""
    calls = _functional_calls(optimizer)
    if calls is None:
        optimizer.step()
        return
    for group, params, state in calls:
        beta1, beta2 = group["betas"]
        torch_adam.adam(
            params,
            [p.grad for p in params],  # type: ignore[misc]  # every one has a gradient (_functional_calls)
            [s["exp_avg"] for s in state],
            [s["exp_avg_sq"] for s in state],
            [],
            [s["step"] for s in state],
            fused=True,
            amsgrad=False,
            beta1=beta1,
            beta2=beta2,
            lr=group["lr"],
            weight_decay=group["weight_decay"],
            eps=group["eps"],
            maximize=group["maximize"],
        )


#: the keyword arguments :func:`step` gives torch's functional Adam
_ADAM_ARGUMENTS = ("fused", "amsgrad", "beta1", "beta2", "lr", "weight_decay", "eps", "maximize")


def _functional_adam_missing() -> Optional[str]:
    """What this torch lacks of the private pieces :func:`step` relies on, or None."""
    try:
        accepted = inspect.signature(torch_adam.adam).parameters
    except (AttributeError, TypeError, ValueError):
        return "torch.optim.adam.adam"
    missing = [f"adam({a}=...)" for a in _ADAM_ARGUMENTS if a not in accepted]
    missing += [f"torch.optim.optimizer.{h}" for h in ("_global_optimizer_pre_hooks", "_global_optimizer_post_hooks")
                if not hasattr(torch_optimizer, h)]
    return ", ".join(missing) or None


_MISSING = _functional_adam_missing()
if _MISSING is not None:  # a torch whose internals moved: the library path, said once
    print(f"sb3_vgcrl: torch {th.__version__} has no {_MISSING}; Adam steps through Optimizer.step()", file=sys.stderr)


#: one parameter group, its parameters that have gradients, and their Adam states
_Call = Tuple[Dict[str, Any], List[th.Tensor], List[Dict[str, th.Tensor]]]


def _functional_calls(optimizer: th.optim.Optimizer) -> Optional[List[_Call]]:
    """Per parameter group with gradients: (group, parameters, their states); ``None`` when only
    ``optimizer.step()`` does the right thing."""
    if _MISSING is not None or type(optimizer) is not th.optim.Adam:
        return None
    # per-optimizer hooks (missing, in a torch whose internals moved, also means the library path); read here, not
    # at import: building an optimizer imports torch._dynamo, which would add 1.7 s to every command's start
    hooks = [getattr(optimizer, h, None) for h in ("_optimizer_step_pre_hooks", "_optimizer_step_post_hooks")]
    if any(h is None or h for h in hooks):
        return None
    if torch_optimizer._global_optimizer_pre_hooks or torch_optimizer._global_optimizer_post_hooks:
        return None
    if getattr(optimizer, "grad_scale", None) is not None or getattr(optimizer, "found_inf", None) is not None:
        return None
    calls: List[_Call] = []
    for group in optimizer.param_groups:
        if not group["fused"] or group["amsgrad"] or group["capturable"] or group["differentiable"] \
                or group.get("decoupled_weight_decay", False) or th.is_tensor(group["lr"]):
            return None
        params = [p for p in group["params"] if p.grad is not None]
        state = [optimizer.state.get(p) or {} for p in params]
        if not all(state) or any(p.grad.is_sparse or p.is_complex() for p in params):
            return None
        if params:
            calls.append((group, params, state))
    return calls
