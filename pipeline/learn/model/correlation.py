"""LCCNet's cost volume (the FlowNet/PWC-Net correlation layer) in pure PyTorch, on any device, with autograd.

Definition (LCCNet's CUDA op with ``kernel_size=1, stride1=stride2=1, pad_size=max_displacement``)::

    out[b, (dy + d) * (2d + 1) + (dx + d), y, x] = (1 / C) * sum_c f1[b, c, y, x] * f2[b, c, y + dy, x + dx]

for ``dy, dx`` in ``[-d, d]`` (``dy`` outer, ``dx`` inner), with ``f2`` zero outside the map (so border pixels
average in zeros, the sum is still divided by the full ``C``). ``f1`` is the RGB feature map, ``f2`` the LiDAR one
(``self.corr(c16, c26)`` in LCCNet). The output has ``(2d + 1)^2`` channels (81 for ``d = 4``) and the input's
``H x W``. The LeakyReLU(0.1) that LCCNet applies to it lives in the network, not here.

How it is computed
------------------
Not as 81 shifted products, but as ``2d + 1`` batched matrix products, one per vertical offset ``dy``: with both
maps in a rows-first, channels-last layout, row ``y`` of ``f1`` (``W x C``) times row ``y + dy`` of the padded
``f2`` (``C x (W + 2d)``) gives every pair ``(x, x')`` of that row pair; the ``2d + 1`` diagonals
``x' = x + dx`` of that ``W x (W + 2d)`` product are read off with one strided view. The backward pass is the
transpose: the incoming gradient is written into the same diagonals of a zero ``W x (W + 2d)`` matrix and two
more batched products per ``dy`` accumulate the gradients of both maps in place.

This spends ``(W + 2d) / (2d + 1)`` times the multiply-adds of the definition (2.7x at LCCNet's 8x16 stride-32
map, 4.4x at a 16x32 map) but runs them in BLAS/cuBLAS matrix products instead of 81 memory-bound elementwise
passes, and it keeps **no** extra tensors for the backward pass (only the two inputs, which the encoders keep alive
anyway); ``tests/benchmarks/bench_correlation.py`` measures it against the straightforward 81-slice loop and one
``unfold`` (several times faster, and a fraction of their autograd memory). For much wider maps (``W`` of a few
hundred) the wasted work grows linearly with ``W``; at the input sizes calibpipe uses it stays below 5x.

Gradients are first order only (``once_differentiable``); the training needs nothing more. dtype: both inputs
are brought to their common dtype (float16/bfloat16 under autocast stays in that dtype).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch.autograd.function import once_differentiable

__all__ = ["correlation", "correlation_channels"]


def correlation_channels(max_displacement: int) -> int:
    """Number of output channels of :func:`correlation`: ``(2d + 1)^2``."""
    return (2 * max_displacement + 1) ** 2


def _rows_channels_last(f: torch.Tensor) -> torch.Tensor:
    """(B, C, H, W) -> contiguous (H, B, W, C): row-major over image rows, so row slices are contiguous."""
    return f.permute(2, 0, 3, 1).contiguous()


def _rows_padded(f2: torch.Tensor, d: int) -> torch.Tensor:
    """(B, C, H, W) -> zero-padded, contiguous (H + 2d, B, C, W + 2d)."""
    return F.pad(f2, (d, d, d, d)).permute(2, 0, 1, 3).contiguous()


def _band(products: torch.Tensor, k: int) -> torch.Tensor:
    """View of the ``k`` diagonals ``x' = x + j`` (j = 0..k-1) of contiguous ``(N, W, W + k - 1)`` matrices."""
    n, w, wp = products.shape
    return products.as_strided((n, w, k), (w * wp, wp + 1, 1), products.storage_offset())


class _Correlation(torch.autograd.Function):
    @staticmethod
    def forward(ctx, f1: torch.Tensor, f2: torch.Tensor, d: int) -> torch.Tensor:  # type: ignore[override]
        b, c, h, w = f1.shape
        k = 2 * d + 1
        a = _rows_channels_last(f1).view(h * b, w, c)
        p = _rows_padded(f2, d)  # (H + 2d, B, C, W + 2d)
        out = f1.new_empty((h, b, w, k, k))  # [y, b, x, dy, dx]
        for i in range(k):  # i = dy + d
            rows = p[i : i + h].view(h * b, c, w + 2 * d)
            out[:, :, :, i, :] = _band(torch.bmm(a, rows), k).view(h, b, w, k)
        out = out.permute(1, 3, 4, 0, 2).reshape(b, k * k, h, w)
        out.div_(c)
        ctx.save_for_backward(f1, f2)
        ctx.d = d
        return out

    @staticmethod
    @once_differentiable
    def backward(ctx, grad: torch.Tensor):  # type: ignore[override]
        f1, f2 = ctx.saved_tensors
        d = ctx.d
        b, c, h, w = f1.shape
        k = 2 * d + 1
        wp = w + 2 * d
        a = _rows_channels_last(f1).view(h * b, w, c)
        p = _rows_padded(f2, d)
        # grad (B, k*k, H, W) -> (H, B, W, dy, dx), scaled by the 1/C of the forward pass.
        g = (grad.to(f1.dtype) / c).view(b, k, k, h, w).permute(3, 0, 4, 1, 2).contiguous()
        need1, need2 = ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        grad_a = torch.zeros_like(a) if need1 else None
        grad_p = torch.zeros_like(p) if need2 else None
        band = a.new_zeros((h * b, w, wp))
        band_view = _band(band, k)
        for i in range(k):
            band_view.copy_(g[:, :, :, i, :].reshape(h * b, w, k))
            if need1:
                rows = p[i : i + h].view(h * b, c, wp)
                grad_a.baddbmm_(band, rows.transpose(1, 2))
            if need2:
                grad_p[i : i + h].view(h * b, c, wp).baddbmm_(a.transpose(1, 2), band)
        grad1 = grad_a.view(h, b, w, c).permute(1, 3, 0, 2) if need1 else None
        grad2 = grad_p.permute(1, 2, 0, 3)[:, :, d : d + h, d : d + w] if need2 else None
        return grad1, grad2, None


def correlation(f1: torch.Tensor, f2: torch.Tensor, max_displacement: int = 4) -> torch.Tensor:
    """Cost volume of two ``(B, C, H, W)`` feature maps -> ``(B, (2d+1)^2, H, W)`` (see the module docstring).

    ``f1`` = RGB features, ``f2`` = LiDAR features (the order matters: ``f2`` is the shifted one).
    """
    if f1.dim() != 4 or f1.shape != f2.shape:
        raise ValueError(
            f"correlation expects two (B, C, H, W) maps of the same shape, got {tuple(f1.shape)} and {tuple(f2.shape)}"
        )
    if f1.device != f2.device:
        raise ValueError(f"correlation inputs are on different devices: {f1.device} and {f2.device}")
    d = int(max_displacement)
    if d < 0:
        raise ValueError(f"max_displacement must be >= 0, got {max_displacement}")
    dtype = torch.promote_types(f1.dtype, f2.dtype)
    return _Correlation.apply(f1.to(dtype), f2.to(dtype), d)
