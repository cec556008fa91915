"""Autograd wrappers of the fused kernels (see ``spa_lite.kernels``); callers pick them through
:func:`spa_lite.kernels.use_kernels` and keep a PyTorch path beside them."""
from __future__ import annotations

import torch
from torch.autograd.function import once_differentiable

from spa_lite import kernels

_F32 = dict(device_type="cpu", cast_inputs=torch.float32)  # under CPU autocast the kernels run in float32


def _require() -> None:
    if not kernels.available():  # loads the library on first use
        raise RuntimeError(f"spa_lite.kernels: the fused kernels are unavailable: {kernels.unavailable_reason()}")


class _Trilinear(torch.autograd.Function):
    @staticmethod
    @torch.amp.custom_fwd(**_F32)
    def forward(ctx, volume, points, bounds, with_grad: bool, basis, sh_start: int):
        basis_arg = volume.new_empty(0) if basis is None else basis
        values, grad = torch.ops.spa_lite.trilinear_forward(volume, points, bounds, with_grad, basis_arg, sh_start)
        ctx.save_for_backward(points, bounds, basis_arg)
        ctx.grid, ctx.channels, ctx.with_grad, ctx.sh_start = tuple(volume.shape[1:4]), volume.shape[4], with_grad, sh_start
        return values, grad

    @staticmethod
    @once_differentiable
    @torch.amp.custom_bwd(device_type="cpu")
    def backward(ctx, g_values, g_grad):
        points, bounds, basis = ctx.saved_tensors
        gs = g_grad if ctx.with_grad else g_values.new_empty(0)
        gv = torch.ops.spa_lite.trilinear_backward(g_values, gs, points, bounds, *ctx.grid, ctx.channels, basis,
                                                   ctx.sh_start)
        return gv, None, None, None, None, None


def trilinear(volume: torch.Tensor, points: torch.Tensor, bounds: torch.Tensor, with_grad: bool,
              basis: torch.Tensor | None = None, sh_start: int = 0) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Channels-last ``volume`` [B, X, Y, Z, C] at ``points`` [B, M, 3] in the box ``bounds`` [B, 2, 3]
    → values [B, M, C] and channel 0's spatial gradient [B, M, 3] (None without ``with_grad``).
    With ``basis`` [B, R, NB] (M = R · S points in ray order) the SH block of 3 NB channels from
    ``sh_start`` comes out contracted with its ray's basis: 3 colour logits instead, [B, M, C − 3 NB + 3].
    No gradient reaches ``points``, ``bounds`` or ``basis``."""
    _require()
    values, grad = _Trilinear.apply(volume, points.detach(), bounds.detach(), with_grad,
                                    None if basis is None else basis.detach(), sh_start)
    return values, grad if with_grad else None


class _DeformAttn(torch.autograd.Function):
    @staticmethod
    @torch.amp.custom_fwd(**_F32)
    def forward(ctx, value, ref, visible, offsets, logits, q):
        q_arg = value.new_empty(0) if q is None else q
        out = torch.ops.spa_lite.deform_attn_forward(value, ref, visible, offsets, logits, q_arg)
        ctx.save_for_backward(value, ref, visible, offsets, logits, q_arg)
        ctx.has_q = q is not None
        return out

    @staticmethod
    @once_differentiable
    @torch.amp.custom_bwd(device_type="cpu")
    def backward(ctx, g):
        value, ref, visible, offsets, logits, q = ctx.saved_tensors
        gv, gr, go, gl, gq = torch.ops.spa_lite.deform_attn_backward(g, value, ref, visible, offsets, logits, q)
        return gv, gr, None, go, gl, gq if ctx.has_q else None


def deform_attn(value: torch.Tensor, ref: torch.Tensor, visible: torch.Tensor, offsets: torch.Tensor,
                logits: torch.Tensor, q: torch.Tensor | None) -> torch.Tensor:
    """Fused multi-view deformable attention (layouts in ``csrc/deform_attn.cpp``) → [B, M, D]."""
    _require()
    return _DeformAttn.apply(value, ref, visible, offsets, logits, q)


__all__ = ["trilinear", "deform_attn"]
