"""Symlog and two-hot: how TD-MPC2 turns reward and value regression into classification."""
from __future__ import annotations

import torch
import torch.nn.functional as F

from agents.common import fused


def symlog(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.log1p(x.abs())


def symexp(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.expm1(x.abs())


class TwoHot:
    """Scalars as distributions over `num_bins` evenly spaced bins of symlog space on [vmin, vmax]."""

    def __init__(self, num_bins: int = 101, vmin: float = -10.0, vmax: float = 10.0):
        self.num_bins, self.vmin, self.vmax = num_bins, vmin, vmax
        self.bin_size = (vmax - vmin) / (num_bins - 1)
        self._bins: dict[torch.device, torch.Tensor] = {}

    def bins(self, device) -> torch.Tensor:
        if device not in self._bins:
            self._bins[device] = torch.linspace(self.vmin, self.vmax, self.num_bins, device=device)
        return self._bins[device]

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """(..., 1) scalars -> (..., num_bins) weights on the two bins around symlog(x)."""
        x = symlog(x).clamp(self.vmin, self.vmax).squeeze(-1)
        position = (x - self.vmin) / self.bin_size
        lower = position.floor().clamp(max=self.num_bins - 2)
        upper_weight = (position - lower).unsqueeze(-1)
        lower = lower.long().unsqueeze(-1)
        target = torch.zeros(*x.shape, self.num_bins, device=x.device, dtype=x.dtype)
        target.scatter_(-1, lower, 1 - upper_weight)
        return target.scatter_add_(-1, lower + 1, upper_weight)

    def decode(self, logits: torch.Tensor) -> torch.Tensor:
        """(..., num_bins) logits -> (..., 1) scalars: symexp of the expected bin (one fused pass on
        the CPU where no gradient is taken)."""
        no_gradient = not (torch.is_grad_enabled() and logits.requires_grad)
        if no_gradient and fused.usable(logits):
            return fused.two_hot_decode(logits, self.vmin, self.bin_size)
        expected = (F.softmax(logits, dim=-1) * self.bins(logits.device)).sum(-1, keepdim=True)
        return symexp(expected)

    def cross_entropy(self, logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """(..., num_bins) logits against (..., 1) scalar targets -> (..., 1) losses."""
        return -(self.encode(target) * F.log_softmax(logits, dim=-1)).sum(-1, keepdim=True)
