"""Flow matching, in the openpi convention (docs/architecture.md), shared by the visual world model and the VLA.

Training: t ~ Beta(1.5, 1) · 0.999 + 0.001, x_t = t · noise + (1 - t) · x, target u = noise - x;
the network predicts v(x_t, t) and the loss is MSE(v, u) on real (unpadded) entries.
Sampling: Euler from t = 1 (pure noise) to t = 0 in ``steps`` steps: x ← x + dt · v with dt = -1/steps.
"""

from __future__ import annotations

from collections.abc import Callable

import torch


def sample_time(batch: int, generator: torch.Generator | None = None, device=None) -> torch.Tensor:
    beta = torch.distributions.Beta(torch.tensor(1.5), torch.tensor(1.0))
    if generator is not None:  # Beta has no generator argument: draw from uniforms via the inverse CDF
        u = torch.rand(batch, generator=generator)
        t = u.pow(1.0 / 1.5)  # Beta(1.5, 1) has CDF t^1.5
    else:
        t = beta.sample((batch,))
    return (t * 0.999 + 0.001).to(device)


def noisy_input(x: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(x_t, target velocity u) for data x, noise and per-sample times t."""
    tt = t.view(-1, *([1] * (x.dim() - 1)))
    return tt * noise + (1 - tt) * x, noise - x


def flow_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """MSE over entries where ``mask`` is true (broadcast over trailing dimensions)."""
    err = (pred - target).pow(2)
    if mask is None:
        return err.mean()
    m = mask.to(err.dtype)
    while m.dim() < err.dim():
        m = m.unsqueeze(-1)
    m = m.expand_as(err)
    return (err * m).sum() / m.sum().clamp(min=1)


@torch.no_grad()
def euler_sample(velocity: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], shape: tuple[int, ...],
                 steps: int = 10, generator: torch.Generator | None = None, device=None,
                 noise: torch.Tensor | None = None) -> torch.Tensor:
    """Integrate dx/dt = v(x, t) from t = 1 to 0. ``velocity(x_t, t)`` gets t of shape (B,)."""
    x = noise if noise is not None else torch.randn(shape, generator=generator, device=device)
    dt = -1.0 / steps
    for k in range(steps):
        t = torch.full((shape[0],), 1.0 + k * dt, device=x.device)
        x = x + dt * velocity(x, t)
    return x
