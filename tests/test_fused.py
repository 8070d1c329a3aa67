"""The fused Linear + max-pool and PReLU of the PointNet (rotlearn.models.fused) against the plain ops."""
from __future__ import annotations

import pytest
import torch

from rotlearn.models.fused import PReLU, linear_max_pool
from rotlearn.models.pointnet import PointNet


def _grads(f, tensors, G):
    tensors = [t.detach().clone().requires_grad_() for t in tensors]
    y = f(*tensors)
    return y, torch.autograd.grad((y * G).sum(), tensors)


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-12), (torch.float32, 1e-4)])
@pytest.mark.parametrize("shape", [(1, 1, 3, 2), (7, 13, 5, 11), (3, 1500, 4, 9), (40, 100, 6, 33)])
def test_linear_max_pool_matches_linear_then_max(dtype, tol, shape):
    B, N, C_in, C_out = shape  # (3, 1500, ...): one sample per chunk; (40, 100, ...): several chunks
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(B, N, C_in, generator=gen, dtype=dtype)
    W = torch.randn(C_out, C_in, generator=gen, dtype=dtype)
    b = torch.randn(C_out, generator=gen, dtype=dtype)
    G = torch.randn(B, C_out, generator=gen, dtype=dtype)
    y, g = _grads(linear_max_pool, (x, W, b), G)
    y0, g0 = _grads(lambda x, W, b: torch.nn.functional.linear(x, W, b).max(1).values, (x, W, b), G)
    # the fused product sums in another order than F.linear: equal up to rounding
    assert (y - y0).abs().max() <= tol * (1 + y0.abs().max())
    for a, c in zip(g, g0):
        assert (a - c).abs().max() <= tol * (1 + c.abs().max())


def test_linear_max_pool_without_bias_and_partial_grads():
    gen = torch.Generator().manual_seed(1)
    x = torch.randn(4, 9, 3, generator=gen, dtype=torch.float64)
    W = torch.randn(5, 3, generator=gen, dtype=torch.float64, requires_grad=True)
    y = linear_max_pool(x, W)  # x needs no gradient
    assert torch.allclose(y, (x @ W.T).max(1).values, rtol=0, atol=1e-12)
    (gw,) = torch.autograd.grad(y.sum(), W)
    W0 = W.detach().clone().requires_grad_()
    (gw0,) = torch.autograd.grad((x @ W0.T).max(1).values.sum(), W0)
    assert torch.allclose(gw, gw0, atol=1e-12)
    with pytest.raises(ValueError, match="B, N >= 1"):
        linear_max_pool(torch.zeros(2, 0, 3), W.detach())


def test_linear_max_pool_gradcheck():
    gen = torch.Generator().manual_seed(2)
    x = torch.randn(3, 6, 4, generator=gen, dtype=torch.float64, requires_grad=True)
    W = torch.randn(5, 4, generator=gen, dtype=torch.float64, requires_grad=True)
    b = torch.randn(5, generator=gen, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(linear_max_pool, (x, W, b))


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_prelu_matches_nn_prelu(dtype):
    gen = torch.Generator().manual_seed(3)
    x = torch.randn(20, 30, 8, generator=gen, dtype=dtype)
    x[0, 0, :3] = 0.0  # the kink: both give gradient a there
    G = torch.randn(x.shape, generator=gen, dtype=dtype)
    ref, fast = torch.nn.PReLU().to(dtype), PReLU().to(dtype)
    with torch.no_grad():
        ref.weight.fill_(0.3)
        fast.weight.fill_(0.3)
    xr, xf = x.clone().requires_grad_(), x.clone().requires_grad_()
    yr, yf = ref(xr), fast(xf)
    assert torch.equal(yr, yf)
    gr = torch.autograd.grad((yr * G).sum(), (xr, ref.weight))
    gf = torch.autograd.grad((yf * G).sum(), (xf, fast.weight))
    rtol = 1e-5 if dtype == torch.float32 else 1e-12
    assert torch.allclose(gr[0], gf[0], rtol=rtol, atol=0)
    assert torch.allclose(gr[1], gf[1], rtol=rtol)
    assert PReLU(4).forward(torch.randn(2, 4)).shape == (2, 4)  # per-channel weights: nn.PReLU's path


def test_pointnet_fused_equals_unfused():
    gen = torch.Generator().manual_seed(4)
    torch.manual_seed(0)
    fused = PointNet(10, (50, 6)).double()
    plain = PointNet(10, (50, 6), fused_pool=False).double()
    plain.load_state_dict(fused.state_dict())  # same parameters, same state-dict keys
    x = torch.randn(8, 50, 6, generator=gen, dtype=torch.float64)
    yf, yp = fused(x), plain(x)
    assert torch.allclose(yf, yp, atol=1e-13)
    yf.square().sum().backward()
    yp.square().sum().backward()
    for (name, pf), pp in zip(fused.named_parameters(), plain.parameters()):
        assert torch.allclose(pf.grad, pp.grad, atol=1e-11, rtol=1e-10), name
