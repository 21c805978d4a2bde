import numpy as np
import ot
import pytest
import torch

from hwm.models.common.flow import euler_sample, flow_loss, noisy_input, sample_time
from hwm.models.common.swd import random_projections, sliced_wasserstein


def test_sliced_wasserstein_matches_pot():
    rng = np.random.default_rng(9_000_000)
    x = rng.normal(size=(40, 8))
    y = rng.normal(loc=0.7, scale=1.3, size=(40, 8))
    theta = random_projections(8, 200, torch.Generator().manual_seed(0), dtype=torch.float64)
    ours = sliced_wasserstein(torch.tensor(x), torch.tensor(y), theta).item()
    ref = ot.sliced_wasserstein_distance(x, y, projections=theta.numpy(), p=2)
    assert ours == pytest.approx(ref, rel=1e-6)


def test_sliced_wasserstein_properties():
    g = torch.Generator().manual_seed(1)
    x = torch.randn(3, 16, 6, generator=g)
    perm = x[:, torch.randperm(16, generator=g)]
    assert torch.allclose(sliced_wasserstein(x, perm, 32, generator=g), torch.zeros(3), atol=1e-6)
    far = sliced_wasserstein(x, x + 5.0, 64, generator=g)
    near = sliced_wasserstein(x, x + 0.5, 64, generator=g)
    assert (far > near).all()
    # Different set sizes are compared by quantiles; a set against its own duplicate is at zero.
    assert sliced_wasserstein(x, torch.cat([x, x], 1), 32, generator=g).abs().max() < 1e-5
    with pytest.raises(ValueError, match="share batch and feature size"):
        sliced_wasserstein(x, torch.randn(3, 16, 5))


def test_sliced_wasserstein_is_differentiable():
    x = torch.randn(2, 10, 4, requires_grad=True)
    y = torch.randn(2, 10, 4)
    sliced_wasserstein(x, y, 16).sum().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all()


def test_flow_matching_conventions():
    g = torch.Generator().manual_seed(0)
    t = sample_time(10_000, g)
    assert t.min() >= 0.001 and t.max() <= 1.0
    assert t.mean().item() == pytest.approx(0.6 * 0.999 + 0.001, abs=0.01)  # Beta(1.5, 1) mean 0.6
    x, noise = torch.ones(4, 3), torch.zeros(4, 3)
    xt, u = noisy_input(x, noise, torch.tensor([1.0, 0.5, 0.0, 0.25]))
    assert torch.allclose(xt[:, 0], torch.tensor([0.0, 0.5, 1.0, 0.75]))
    assert torch.allclose(u, -x)
    mask = torch.tensor([True, False, True, True])
    assert flow_loss(torch.zeros(4, 3), torch.ones(4, 3) * torch.tensor([1, 9, 1, 1.0]).view(4, 1), mask) == 1.0


def test_euler_with_the_true_velocity_recovers_the_data():
    target = torch.tensor([[2.0, -1.0]])
    noise = torch.randn(1, 2)
    # For a single data point the optimal velocity is (x_t - target) / t.
    out = euler_sample(lambda x, t: (x - target) / t.view(-1, 1), (1, 2), steps=10, noise=noise)
    assert torch.allclose(out, target, atol=1e-5)
