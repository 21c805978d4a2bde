"""Sliced Wasserstein distance between token sets (the visual world model's loss).

For sets X (B, N, D) and Y (B, M, D) with N == M and uniform weights, projecting onto a direction
θ and sorting gives the exact 1-D optimal transport; averaging |sort(Xθ) - sort(Yθ)|^p over random
unit directions estimates SW_p^p. With N != M the sorted projections are compared at matching
quantile levels of the empirical quantile functions (exact when one size divides the other).
"""

from __future__ import annotations

import torch


def random_projections(dim: int, n: int, generator: torch.Generator | None = None,
                       device: torch.device | None = None, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """(dim, n) unit directions, uniform on the sphere."""
    theta = torch.randn(dim, n, generator=generator, device=device, dtype=dtype)
    return theta / theta.norm(dim=0, keepdim=True)


def _quantiles(sorted_proj: torch.Tensor, m: int) -> torch.Tensor:
    """The empirical quantile function (a step function) of (B, N, P) sorted values at m midpoints."""
    n = sorted_proj.shape[1]
    if n == m:
        return sorted_proj
    levels = (torch.arange(m, device=sorted_proj.device, dtype=torch.float64) + 0.5) / m
    idx = (levels * n).floor().long().clamp(max=n - 1)
    return sorted_proj[:, idx]


def sliced_wasserstein(x: torch.Tensor, y: torch.Tensor, projections: torch.Tensor | int = 64, p: int = 2,
                       generator: torch.Generator | None = None) -> torch.Tensor:
    """SW_p between the token sets of each batch element; returns (B,). Differentiable in x and y."""
    if x.dim() == 2:
        x, y = x.unsqueeze(0), y.unsqueeze(0)
    if x.shape[0] != y.shape[0] or x.shape[-1] != y.shape[-1]:
        raise ValueError(f"token sets must share batch and feature size, got {tuple(x.shape)} and {tuple(y.shape)}")
    theta = (random_projections(x.shape[-1], projections, generator, x.device, x.dtype)
             if isinstance(projections, int) else projections.to(x))
    px = torch.sort(x @ theta, dim=1).values
    py = torch.sort(y @ theta, dim=1).values
    m = max(px.shape[1], py.shape[1])
    diff = (_quantiles(px, m) - _quantiles(py, m)).abs().pow(p)
    return diff.mean(dim=(1, 2)).pow(1.0 / p)
