"""One builder for every network head: ``mlp()``. Ensembles are the same layers with a leading
member dimension (batched matmuls, one call for all members, any subset of members on demand)."""
from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.nn as nn
import torch.nn.functional as F

from agents.common import fused


def _mish_parts(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """e = exp(x) (x capped at 20) and t = tanh(softplus(x)) = n / (n + 2), n = e (e + 2): one exp,
    each step in place where it can be (a CPU layer's elementwise cost is its memory passes)."""
    e = x.clamp(max=20.0).exp_()
    t = e + 2
    t.mul_(e)
    return e, t.div_(t + 2)


class _MishFunction(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x):
        e, t = _mish_parts(x)
        ctx.save_for_backward(x, t, e)
        return x * t

    @staticmethod
    def backward(ctx, grad):
        """grad (t + x (1 - t^2) e / (1 + e)), in two fresh buffers."""
        x, t, e = ctx.saved_tensors
        slope = (t * t).neg_().add_(1).mul_(x)
        sigmoid = e + 1
        torch.div(e, sigmoid, out=sigmoid)
        return slope.mul_(sigmoid).add_(t).mul_(grad)


class Mish(nn.Module):
    """x tanh(softplus(x)) from a single exp, in place when no gradient is needed: the same values
    as F.mish (within 1e-6) about 3x faster on the CPU, where F.mish costs ~2/5 of a 512-wide layer."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if torch.is_grad_enabled() and x.requires_grad:
            return _MishFunction.apply(x)
        return _mish_parts(x)[1].mul_(x)


class SimNorm(nn.Module):
    """Simplicial normalisation (TD-MPC2): a softmax over each group of `group` latent units."""

    def __init__(self, group: int = 8):
        super().__init__()
        self.group = group

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shape = x.shape
        return F.softmax(x.reshape(*shape[:-1], -1, self.group), dim=-1).reshape(shape)


class Dropout(nn.Module):
    """Inverted dropout (nn.Dropout's i.i.d. Bernoulli(p) mask, kept values scaled by 1 / (1 - p)),
    its mask drawn as geometric gaps between dropped elements: ~p n random draws instead of n. On the
    CPU bernoulli_ cost ~6 ms per Q-ensemble layer at model size 1, 5x this. The mask is exact unless
    the drops outnumber the gaps drawn (mean + 8 sd + 16): then the tail keeps all (p < 1e-15)."""

    def __init__(self, p: float):
        super().__init__()
        if not 0 <= p < 1:
            raise ValueError(f"dropout probability must be in [0, 1), got {p}")
        self.p = p

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0:
            return x
        return x * self.mask(x)

    def mask(self, x: torch.Tensor) -> torch.Tensor:
        """A fresh multiplier for ``x`` (its shape): 0 where dropped, 1 / (1 - p) where kept."""
        n = x.numel()
        expected = n * self.p
        gaps = torch.empty(int(expected + 8 * math.sqrt(expected) + 16), dtype=torch.float64, device=x.device)
        dropped = gaps.geometric_(self.p).cumsum_(0).sub_(1).clamp_(max=n).long()  # past the end: a spare slot
        keep = torch.full((n + 1,), 1 / (1 - self.p), dtype=x.dtype, device=x.device)
        keep[dropped] = 0
        return keep[:n].view_as(x)


def two_members(indices: torch.Tensor) -> torch.Tensor | slice:
    """Two ensemble members' indices as the strided slice of them in ascending order, which the layers
    take as a view of those members' weights (index_select copied ~4 MB per Q call at model size 5).
    The order is lost, which a mean or a minimum of the two does not see (nor, in distribution, the
    i.i.d. dropout masks of the policy objective's Q). The indices stay as they are under
    torch.compile (no slicing by a tensor's values) and on a GPU (reading them waits for it)."""
    if torch.compiler.is_compiling() or not indices.is_cpu:
        return indices
    low, high = sorted(indices.tolist())
    return slice(low, high + 1, high - low)


def _params(layer: nn.Module, members: torch.Tensor | slice | None, detach: bool):
    # From the dict itself: nn.Module.__getattr__ costs ~2 us a read on the 2-core CPUs (a failed lookup
    # first), a tenth of a small layer's call, and a plan makes ~100 layer calls.
    weight, bias = layer._parameters["weight"], layer._parameters["bias"]
    if isinstance(members, slice):  # two_members: a view
        weight, bias = weight[members], bias[members]
    elif members is not None:  # index_select copies whole members; weight[members] gathers elementwise, 7x slower
        weight, bias = weight.index_select(0, members), bias.index_select(0, members)
    return (weight.detach(), bias.detach()) if detach else (weight, bias)


class Pair(NamedTuple):
    """A network's input [z, a] kept as its two parts: the first layer multiplies each by its own
    columns of the weight. z has a's rows, or one row for all of them (``shared``)."""
    z: torch.Tensor
    a: torch.Tensor

    @property
    def shared(self) -> bool:
        return self.z.shape[:-1] != self.a.shape[:-1]

    def flat(self) -> "Pair":
        return Pair(self.z.reshape(-1, self.z.shape[-1]), self.a.reshape(-1, self.a.shape[-1]))

    def columns(self, weight: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A Linear weight's input columns for z and for a (dim 1 of (out, in) and of (K, in, out))."""
        return weight.split([self.z.shape[-1], self.a.shape[-1]], dim=1)


def concat(z: torch.Tensor, a: torch.Tensor) -> torch.Tensor | Pair:
    """[z, a] along the last dim, or, where z is one row shared by all of a's rows (the search's
    starting latent beside 512 sampled actions), the Pair: the first layer then multiplies z once,
    not once per row (Linear.fold)."""
    if z.shape[:-1] == a.shape[:-1]:
        return torch.cat([z, a], dim=-1)
    if z.shape[:-1].numel() != 1:
        raise ValueError(f"latents {tuple(z.shape)} and actions {tuple(a.shape)}: z must match a's rows or be one row")
    return Pair(z, a)


def _per_member(x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """An ensemble layer's input as (K, N, in): a shared (N, in) one viewed once per member."""
    return x.unsqueeze(0).expand(weight.shape[0], -1, -1) if x.dim() == 2 else x


class Linear(nn.Module):
    """y = x W^T + b for one network, or for `members` networks at once. An ensemble layer takes a
    shared (N, in) input or a per-member (K, N, in) one and returns (K, N, out); ``members`` (indices,
    or ``two_members``' slice) picks a subset. The input may be a Pair (``fold``, ``product``).
    Weights: truncated normal (std 0.02), biases zero."""

    def __init__(self, in_dim: int, out_dim: int, members: int | None = None, init: str = "trunc_normal"):
        super().__init__()
        self.members = members
        shape = (out_dim, in_dim) if members is None else (members, in_dim, out_dim)
        weight = torch.empty(shape)
        if init == "orthogonal":  # TD-MPC: unit-gain weights keep signals O(1) without LayerNorm
            for matrix in weight.reshape(-1, *shape[-2:]):
                nn.init.orthogonal_(matrix)
        else:
            nn.init.trunc_normal_(weight, std=0.02)
        self.weight = nn.Parameter(weight)
        self.bias = nn.Parameter(torch.zeros((out_dim,) if members is None else (members, 1, out_dim)))

    def forward(self, x, members: torch.Tensor | None = None, detach: bool = False) -> torch.Tensor:
        return self.product(*self.fold(x, *_params(self, members, detach)))

    def fold(self, x, weight: torch.Tensor, bias: torch.Tensor):
        """(x, weight, bias) of the product; for a shared Pair: a, a's columns of the weight, and the
        bias plus z's share of the product, z W_z^T, computed once for every row."""
        if not (isinstance(x, Pair) and x.shared):
            return x, weight, bias
        if self.members is not None:
            raise ValueError("an ensemble layer takes a (latent, action) pair only with a latent per action")
        w_z, w_a = x.columns(weight)
        return x.a, w_a, F.linear(x.z.reshape(1, -1), w_z, bias).reshape(-1)

    def product(self, x, weight: torch.Tensor, bias: torch.Tensor | None = None) -> torch.Tensor:
        """x W^T + b with the weight and bias ``_params`` gave; without a bias for a caller that adds
        it itself (Block). A Pair of equal rows (the policy objective's Q, whose gradient is a's
        alone): z's product, then a's added to it, so autograd forms no gradient for z's columns."""
        if isinstance(x, Pair):
            w_z, w_a = x.columns(weight)
            partial, a = self.product(x.z, w_z, bias), x.a
            if self.members is None:
                flat = torch.addmm(partial.reshape(-1, partial.shape[-1]), a.reshape(-1, a.shape[-1]), w_a.t())
                return flat.view_as(partial)
            return torch.baddbmm(partial, _per_member(a, w_a), w_a)
        if self.members is None:
            return F.linear(x, weight, bias)
        x = _per_member(x, weight)
        return torch.bmm(x, weight) if bias is None else torch.baddbmm(bias, x, weight)


class LayerNorm(nn.Module):
    """LayerNorm with a gain and bias per ensemble member."""

    def __init__(self, dim: int, members: int | None = None):
        super().__init__()
        self.dim, self.members = dim, members
        shape = (dim,) if members is None else (members, 1, dim)
        self.weight, self.bias = nn.Parameter(torch.ones(shape)), nn.Parameter(torch.zeros(shape))

    def forward(self, x: torch.Tensor, members: torch.Tensor | None = None, detach: bool = False) -> torch.Tensor:
        weight, bias = _params(self, members, detach)
        if self.members is None:
            return F.layer_norm(x, (self.dim,), weight, bias)
        return torch.addcmul(bias, F.layer_norm(x, (self.dim,)), weight)


class Block(nn.Module):
    """Linear -> [Dropout] -> LayerNorm -> activation: every hidden layer of TD-MPC2. On the CPU the
    linear layer's bias, the dropout mask, LayerNorm and Mish run as one fused pass after a
    bias-free matrix product (fused.py), and so do the bias, LayerNorm and SimNorm of a latent's
    output layer."""

    def __init__(self, in_dim: int, out_dim: int, act: nn.Module, dropout: float = 0.0, members: int | None = None,
                 norm: bool = True, init: str = "trunc_normal"):
        super().__init__()
        self.linear = Linear(in_dim, out_dim, members, init)
        self.dropout = Dropout(dropout) if dropout else None
        self.norm = LayerNorm(out_dim, members) if norm else None
        self.act = act
        self.norm_mish = norm and isinstance(act, Mish)
        self.norm_simnorm = norm and isinstance(act, SimNorm) and members is None

    def forward(self, x, members: torch.Tensor | None = None, detach: bool = False) -> torch.Tensor:
        parts = self._modules  # read once: see _params
        linear, dropout, norm, act = parts["linear"], parts.get("dropout"), parts.get("norm"), parts["act"]
        x, weight, lbias = linear.fold(x, *_params(linear, members, detach))
        if self.norm_mish and fused.usable(x.a if isinstance(x, Pair) else x):
            x = linear.product(x, weight)
            keep = dropout.mask(x) if dropout is not None and dropout.training else None
            return fused.linear_bias_layer_norm_mish(x, lbias, *_params(norm, members, detach), keep,
                                                     in_place=True)  # x: this block's own temporary
        if self.norm_simnorm and not isinstance(x, Pair) and fused.usable(x):
            return fused.linear_bias_layer_norm_simnorm(linear.product(x, weight), lbias, *_params(norm, None, False),
                                                        act.group)
        x = linear.product(x, weight, lbias)
        if dropout is not None:
            x = dropout(x)
        if norm is not None:
            x = norm(x, members, detach)
        return act(x)


class MLP(nn.Module):
    def __init__(self, layers: list[nn.Module], members: int | None):
        super().__init__()
        self.layers, self.members = nn.ModuleList(layers), members

    def forward(self, x, members: torch.Tensor | None = None, detach: bool = False) -> torch.Tensor:
        """(..., in) -> (..., out), the input a tensor or a Pair; an ensemble gives (K, ..., out), K =
        len(members) or all. ``detach``: without gradients to the parameters (gradients still flow to ``x``)."""
        if self.members is not None:
            lead = (x.a if isinstance(x, Pair) else x).shape[:-1]
            x = x.flat() if isinstance(x, Pair) else x.reshape(-1, x.shape[-1])
        for layer in self._modules["layers"]:  # see _params
            x = layer(x, members, detach)
        return x if self.members is None else x.reshape(x.shape[0], *lead, x.shape[-1])


def mlp(in_dim: int, hidden: list[int], out_dim: int, out_act: nn.Module | None = None,
        act: type | list[type] = Mish, dropout: float = 0.0, members: int | None = None,
        norm: bool | list[bool] = True, zero_out: bool = False, init: str = "trunc_normal") -> MLP:
    """Hidden Blocks (Linear, LayerNorm, `act`), `dropout` after the first layer only; the output
    layer is a Block with `out_act` (e.g. SimNorm) if given, else a plain Linear (zeroed if `zero_out`:
    a two-hot head then starts at a uniform distribution, i.e. predicts 0). ``members``: an ensemble.
    ``act`` and ``norm`` may be lists, one entry per hidden layer (TD-MPC's Q: LayerNorm+Tanh, then ELU);
    ``init``: "trunc_normal" (TD-MPC2) or "orthogonal" (TD-MPC)."""
    dims = [in_dim, *hidden]
    acts = act if isinstance(act, list) else [act] * len(hidden)
    norms = norm if isinstance(norm, list) else [norm] * len(hidden)
    layers: list[nn.Module] = [Block(a, b, acts[i](), dropout if i == 0 else 0.0, members, norms[i], init)
                               for i, (a, b) in enumerate(zip(dims[:-1], dims[1:]))]
    if out_act is not None:
        layers.append(Block(dims[-1], out_dim, out_act, members=members, norm=norms[-1] if norms else True,
                            init=init))
    else:
        last = Linear(dims[-1], out_dim, members, init)
        if zero_out:
            nn.init.zeros_(last.weight)
        layers.append(last)
    return MLP(layers, members)


def maybe_compile(fn, mode: str | None):
    """``fn`` itself when ``mode`` is None, else ``torch.compile(fn, mode=mode)`` (the GPU path)."""
    if mode is None:
        return fn
    fused.before_compile()
    return torch.compile(fn, mode=mode)


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """target <- (1 - tau) target + tau source, in place (the EMA of target networks)."""
    with torch.no_grad():
        torch._foreach_lerp_(list(target.parameters()), list(source.parameters()), tau)


def param_count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


def squashed_gaussian(mean: torch.Tensor, log_std: torch.Tensor, noise: torch.Tensor | None = None):
    """tanh(mean + std * noise), and the log-probability of the Gaussian sample before the squash
    (summed over action dims): TD-MPC2's entropy term uses it without the tanh correction."""
    if noise is None:
        noise = torch.randn_like(mean)
    log_prob = (-0.5 * noise.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1, keepdim=True)
    return torch.tanh(mean + log_std.exp() * noise), log_prob
