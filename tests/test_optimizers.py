"""optimizers.step / zero_grad against torch's Adam.step / zero_grad: the same parameters and state."""

import pytest
import torch as th

from sb3_vgcrl import optimizers


def _twins(seed=0, **adam_kwargs):
    """Two copies of the same small network, each with its own Adam built from ``adam_kwargs``."""
    nets = []
    for _ in range(2):
        th.manual_seed(seed)
        net = th.nn.Sequential(th.nn.Linear(5, 16), th.nn.ReLU(), th.nn.Linear(16, 3))
        nets.append((net, th.optim.Adam(net.parameters(), **adam_kwargs)))
    return nets


def _run(nets, steps=6, lr_schedule=(1e-2, 1e-2, 5e-3)):
    """The same losses and learning rates on both nets: the first steps with ``optimizers``, the second with torch."""
    for i in range(steps):
        x = th.randn(32, 5, generator=th.Generator().manual_seed(i))
        for k, (net, optimizer) in enumerate(nets):
            for group in optimizer.param_groups:
                group["lr"] = lr_schedule[i % len(lr_schedule)]
            (optimizers.zero_grad if k == 0 else th.optim.Optimizer.zero_grad)(optimizer)
            (net(x) ** 2).mean().backward()
            (optimizers.step if k == 0 else type(optimizer).step)(optimizer)


@pytest.mark.parametrize("kwargs", [dict(fused=True), dict(fused=True, weight_decay=0.1, maximize=True, betas=(0.8, 0.99)),
                                    dict(fused=True, amsgrad=True), dict(), dict(foreach=True)])
def test_step_equals_adams_step(kwargs):
    nets = _twins(**kwargs)
    _run(nets)
    (ours, our_optimizer), (torchs, torch_optimizer) = nets
    for p, q in zip(ours.parameters(), torchs.parameters()):
        th.testing.assert_close(p, q, rtol=0, atol=0)
        state, torch_state = our_optimizer.state[p], torch_optimizer.state[q]
        assert state.keys() == torch_state.keys()
        for key in state:
            th.testing.assert_close(state[key], torch_state[key], rtol=0, atol=0, msg=key)
    assert int(our_optimizer.state[next(ours.parameters())]["step"]) == 6


def test_step_takes_the_fast_path_only_for_plain_fused_adam():
    (net, optimizer), _ = _twins(fused=True)
    assert optimizers._functional_calls(optimizer) == [], "no gradients yet: nothing to step"
    (net(th.randn(4, 5)) ** 2).sum().backward()
    assert optimizers._functional_calls(optimizer) is None, "no state yet: Adam.step creates it"
    optimizers.step(optimizer)
    (net(th.randn(4, 5)) ** 2).sum().backward()
    calls = optimizers._functional_calls(optimizer)
    assert calls is not None and len(calls) == 1 and len(calls[0][1]) == 4
    seen = []
    handle = optimizer.register_step_post_hook(lambda *args: seen.append(1))
    assert optimizers._functional_calls(optimizer) is None
    optimizers.step(optimizer)
    assert seen == [1], "a registered hook runs: the step went through Adam.step"
    handle.remove()
    adamw = th.optim.AdamW(net.parameters(), fused=True)
    assert optimizers._functional_calls(adamw) is None


def test_zero_grad_clears_every_gradient():
    (net, optimizer), _ = _twins(fused=True)
    (net(th.randn(4, 5)) ** 2).sum().backward()
    assert all(p.grad is not None for p in net.parameters())
    optimizers.zero_grad(optimizer)
    assert all(p.grad is None for p in net.parameters())
