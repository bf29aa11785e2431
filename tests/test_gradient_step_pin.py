"""VGCRLSAC's parameters after a fixed run of gradient steps, pinned (issue 38: the gradient step was reshaped
without changing a number). ``tests/data/gradient_step_pin.json`` was written by this file's ``_pinned_numbers``
on the code before the reshaping (main at 1fad192); regenerate it only for a change that is meant to change
training:

    OMP_NUM_THREADS=1 python -m tests.test_gradient_step_pin
"""

import json
import pathlib
import platform
from typing import Any, Dict

import numpy as np
import pytest
import torch as th

from sb3_vgcrl import VGCRLSAC
from tests.helpers import TINY_SAC, pendulum

PIN = pathlib.Path(__file__).resolve().parent / "data" / "gradient_step_pin.json"
#: q's settings that take different paths through the step: SAC's batch shared, q's own batches, two q steps, SN
CASES: Dict[str, Dict[str, Any]] = {
    "shared": {},
    "own_batch": {"posterior_batch_size": 48},
    "two_q_steps": {"posterior_gradient_steps": 2},
    "spectral_norm": {"spectral_norm": 2.0, "posterior": {"family": "gaussian", "std": "learned", "mapping": "mlp"}},
}
#: the parameters' values at these flat positions are pinned, with each tensor's sum and sum of squares
PROBES = 16


def machine() -> str:
    """The CPU model and torch version: float kernels (and so the last bits of every step) follow them."""
    model = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as file:
            model = next(line.split(":", 1)[1].strip() for line in file if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{model}; torch {th.__version__}"


def _pinned_numbers(case: str) -> Dict[str, Dict[str, Any]]:
    """Train a tiny model 160 env steps (60 gradient steps after 100 random ones) and read its parameters."""
    th.manual_seed(0)
    model = VGCRLSAC("MultiInputPolicy", pendulum(), seed=0, device="cpu", **TINY_SAC, **CASES[case])
    model.learn(160)
    tensors = {f"policy.{k}": v for k, v in model.policy.state_dict().items()}
    tensors.update({f"q.{k}": v for k, v in model.posterior.state_dict().items()})
    numbers = {}
    for name, tensor in sorted(tensors.items()):
        flat = tensor.detach().double().flatten()
        idx = np.linspace(0, flat.numel() - 1, min(PROBES, flat.numel())).astype(int)
        numbers[name] = {"sum": float(flat.sum()), "sum_sq": float((flat ** 2).sum()), "probes": flat[idx].tolist()}
    # the pinned file keeps the key it was written with (before q's rename)
    numbers["_counts"] = {"n_updates": model._n_updates, "disc_n_updates": model.posterior_n_updates}
    return numbers


@pytest.mark.parametrize("case", list(CASES))
def test_parameters_after_gradient_steps_equal_the_pinned_ones(case):
    """To 1e-6 on the CPU model and torch the numbers were pinned on; elsewhere (other float kernels, whose last
    bits Adam's sign-like steps can grow) to 1e-3, which a change of the step still fails."""
    data = json.loads(PIN.read_text())
    pinned = data[case]
    tolerance = 1e-6 if data.get("_machine") == machine() else 1e-3
    now = _pinned_numbers(case)
    assert now["_counts"] == pinned["_counts"]
    assert sorted(now) == sorted(pinned)
    for name in pinned:
        if name == "_counts":
            continue
        for key in ("sum", "sum_sq", "probes"):
            np.testing.assert_allclose(now[name][key], pinned[name][key], rtol=tolerance, atol=tolerance,
                                       err_msg=f"{case} {name} {key}")


if __name__ == "__main__":
    th.set_num_threads(1)
    PIN.write_text(json.dumps({"_machine": machine(), **{case: _pinned_numbers(case) for case in CASES}}, indent=1) + "\n")
    print(f"wrote {PIN}")
