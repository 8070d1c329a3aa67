"""A fused per-point Linear + global max-pool with a sparse backward (the PointNet's last point layer).

``linear_max_pool(x, W, b) = max_n (x_n W^T + b) = max_n (x_n W^T) + b`` for ``x`` (B, N, C_in),
``W`` (C_out, C_in), ``b`` (C_out,) -> (B, C_out). The two forms are equal in floating point too
(rounding is monotone, so adding ``b`` after the max gives the same value), so this is the same
function as ``nn.Linear`` followed by ``max(dim=1)``, value and gradient equal up to the summation
order of the matrix products.

Why it is faster: the unfused pair writes and reads the (B, N, C_out) activations (40 MB for the
Wahba batch, 100 x 100 points x 1024 channels) and its backward multiplies a (B N, C_out) gradient
that is zero except at the B x C_out argmax entries with dense matrices. Here the forward runs in
chunks of a few samples (the activations of one chunk stay in cache, laid out (c, C_out, N) so that
the max reduces over the contiguous dimension: reducing over the middle dimension of (c, N, C_out)
made a 1,300-point ShapeNet cloud ~3x slower per point than a 100-point one) and keeps only the argmax
indices; the backward uses that sparsity: with ``k[b, c]`` the argmax point of channel ``c`` in
sample ``b`` and ``g`` (B, C_out) the output gradient,

    dW[c] = sum_b g[b, c] x[b, k[b, c]],   dx[b, n] = sum_{c: k[b, c] = n} g[b, c] W[c],   db = sum_b g[b]

i.e. two sparse-dense products with B x C_out non-zeros, about N times fewer operations than the
dense backward.
"""
from __future__ import annotations

import warnings

import torch
from torch import nn

__all__ = ["linear_max_pool", "PReLU"]

#: Points per forward chunk on CPU: 1024 points x 1024 channels of float32 is 4 MB.
CHUNK_POINTS = 1024


def _sparse_csr(crow: torch.Tensor, col: torch.Tensor, values: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "sparse CSR support is in beta", invariant checks off
        return torch.sparse_csr_tensor(crow, col, values, size=size, check_invariants=False)


class _LinearMaxPool(torch.autograd.Function):
    """(B, N, C_in), (C_out, C_in), (C_out,) -> (B, C_out); see the module docstring."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None):
        B, N, C_in = x.shape
        C = weight.shape[0]
        values = x.new_empty(B, C)
        index = torch.empty(B, C, dtype=torch.long, device=x.device)
        step = max(1, CHUNK_POINTS // N) if x.device.type == "cpu" else B
        for s in range(0, B, step):
            # (c, C_out, N) in cache: the reduction runs over the contiguous last dimension (reducing over
            # the middle one of (c, N, C_out) is ~10x slower for one sample of 1,300 points)
            xs = x[s:s + step]
            y = torch.bmm(weight.expand(len(xs), -1, -1), xs.transpose(1, 2))
            torch.max(y, 2, out=(values[s:s + step], index[s:s + step]))
        ctx.save_for_backward(x, weight, index)
        ctx.has_bias = bias is not None
        return values + bias if bias is not None else values

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        x, weight, index = ctx.saved_tensors
        B, N, C_in = x.shape
        C = weight.shape[0]
        grad = grad.contiguous()
        flat = (index + N * torch.arange(B, device=x.device)[:, None]).reshape(-1)  # (B C_out,) rows of x
        grad_x = grad_w = grad_b = None
        if ctx.needs_input_grad[0]:
            # (B N, C_out) sparse, row p holds g[b, c] at column c for every c with argmax p
            key = flat.int() if B * N < 2**31 else flat  # int32 sorts twice as fast
            order = torch.argsort(key, stable=True)  # columns ascending within a row
            crow = torch.zeros(B * N + 1, dtype=torch.long, device=x.device)
            torch.cumsum(torch.bincount(flat, minlength=B * N), 0, out=crow[1:])
            S = _sparse_csr(crow, order % C, grad.reshape(-1)[order], (B * N, C))
            grad_x = (S @ weight).view(B, N, C_in)
        if ctx.needs_input_grad[1]:
            # (C_out, B N) sparse, row c holds g[b, c] at column b N + k[b, c]: exactly B per row
            crow = torch.arange(0, C * B + 1, B, device=x.device)
            St = _sparse_csr(crow, flat.view(B, C).T.reshape(-1), grad.T.reshape(-1), (C, B * N))
            grad_w = St @ x.reshape(B * N, C_in)
        if ctx.has_bias and ctx.needs_input_grad[2]:
            grad_b = grad.sum(0)
        return grad_x, grad_w, grad_b


def linear_max_pool(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None = None) -> torch.Tensor:
    """``max_n (x W^T + b)`` over the points: (B, N, C_in) -> (B, C_out), fused, sparse backward."""
    if x.ndim != 3 or x.shape[1] == 0:
        raise ValueError(f"linear_max_pool expects (B, N >= 1, C_in) input, got {tuple(x.shape)}")
    return _LinearMaxPool.apply(x, weight, bias)


class _PReLU1(torch.autograd.Function):
    """``torch.prelu(x, a)`` for a one-element ``a`` (CPU), with the same backward in three passes:
    ``dx = g + (a - 1) g [x <= 0]``, ``da = <g, min(x, 0)>``."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, a: torch.Tensor):
        ctx.save_for_backward(x, a)
        return torch.prelu(x, a)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        x, a = ctx.saved_tensors
        grad = grad.contiguous()
        grad_x = torch.addcmul(grad, grad, x <= 0, value=a.item() - 1.0) if ctx.needs_input_grad[0] else None
        grad_a = None
        if ctx.needs_input_grad[1]:
            grad_a = torch.dot(grad.reshape(-1), x.clamp(max=0).reshape(-1)).reshape(a.shape)
        return grad_x, grad_a


class PReLU(nn.PReLU):
    """``nn.PReLU`` (same parameter, same function and gradient up to rounding) whose
    single-parameter CPU case runs through ``_PReLU1``: ``torch.prelu``'s CPU backward is about
    twice as slow (it reduces the weight gradient through a broadcast path). Elsewhere: ``nn.PReLU``."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.weight.numel() != 1 or x.device.type != "cpu":
            return super().forward(x)
        return _PReLU1.apply(x, self.weight)
