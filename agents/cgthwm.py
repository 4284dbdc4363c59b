"""CG-THWM's temporal haptic world model (paper, Sec. IV-B) on the TD-MPC2 backbone.

Eq. (2): a state encoder h(s_prop) -> x, a temporal haptic encoder g(f_t) -> u over the k-frame
wrench window, and a fusion z = phi(x, u) with SimNorm; dynamics, reward, value and policy prior
are TD-MPC2's, on z. Because z is the encoder's output, haptics reach the consistency target
(eq. 5), planning (eq. 3) and the policy objective (eq. 4) with no other change.

g embeds each frame (symlog of the wrench, so contact spikes of hundreds of N and 0.1 N
resting loads are both resolved) with a learned position, then pools the frames with a learned
query (single-head attention). With k <= 10 frames this is cheaper than a transformer, and its
weights are a distribution over frames that shows which moments of contact the model attends to.
phi gates the haptic feature by the state (a contact matters differently by where the peg is).
The haptic ablation (``ablation=haptic``) keeps this network and feeds it an all-zero window;
without a haptics key (``ablation=haptic_removed``) the agent is exactly TD-MPC2 on s_prop.
"""
from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn as nn

from agents.common.math import symlog
from agents.common.nets import LayerNorm, Linear, Mish, SimNorm, mlp
from agents.common.obs import obs_shapes
from agents.tdmpc2 import TDMPC2Agent, resolved_params

WRENCH = 6


class TemporalHapticEncoder(nn.Module):
    """g: (..., k, 6) wrench window -> (..., dim) feature and (..., k) attention over frames."""

    def __init__(self, window: int, dim: int):
        super().__init__()
        self.frame = mlp(WRENCH, [dim], dim, out_act=Mish())
        self.position = nn.Parameter(torch.zeros(window, dim))
        self.query = nn.Parameter(nn.init.trunc_normal_(torch.empty(dim), std=0.02))
        self.key, self.value = Linear(dim, dim), Linear(dim, dim)
        self.out = LayerNorm(dim)  # u at the scale of the state feature x, which ends in a LayerNorm too
        self.scale = 1 / math.sqrt(dim)

    def forward(self, window: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        frames = self.frame(symlog(window)) + self.position                 # (..., k, dim)
        weights = torch.softmax((self.key(frames) @ self.query) * self.scale, dim=-1)
        return self.out((weights.unsqueeze(-1) * self.value(frames)).sum(-2)), weights


class FusedEncoder(nn.Module):
    """The flat observation (its keys flattened in sorted order, agents/common/obs.py) -> z =
    phi(h(s), g(f)): the ``haptics`` window feeds g, every other key (the state, and ComplexPeg-Hole's
    annotations where they are observed) feeds h."""

    def __init__(self, shapes: dict[str, tuple], cfg: dict):
        super().__init__()
        offset = 0
        for key, shape in shapes.items():  # sorted keys, as flatten_batch lays them out
            if key == "haptics":
                self.haptic_start = offset
            offset += int(np.prod(shape))
        self.window, hidden = int(shapes["haptics"][0]), cfg["enc_dim"]
        self.haptic_end = self.haptic_start + self.window * WRENCH
        state_dim = offset - self.window * WRENCH
        self.state = mlp(state_dim, [hidden] * (cfg["num_enc_layers"] - 1), hidden, out_act=Mish())   # h
        self.haptic = TemporalHapticEncoder(self.window, cfg["haptic_dim"])                             # g
        self.gate = Linear(hidden + cfg["haptic_dim"], cfg["haptic_dim"])                           # phi
        self.fuse = mlp(hidden + cfg["haptic_dim"], [], cfg["latent_dim"], out_act=SimNorm(cfg["simnorm_dim"]))
        self.last_attention: torch.Tensor | None = None                    # for the diagnostics

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        window = obs[..., self.haptic_start:self.haptic_end].reshape(*obs.shape[:-1], self.window, WRENCH)
        rest = obs[..., self.haptic_end:]
        x = self.state(torch.cat([obs[..., :self.haptic_start], rest], dim=-1) if self.haptic_start else rest)
        u, self.last_attention = self.haptic(window)
        gated = torch.sigmoid(self.gate(torch.cat([x, u], dim=-1))) * u
        return self.fuse(torch.cat([x, gated], dim=-1))


class CGTHWMAgent(TDMPC2Agent):
    def __init__(self, obs_space, action_space, params: dict, seed: int, device: str = "cpu"):
        cfg = resolved_params(params)
        encoder = None
        if "haptics" in obs_space.spaces:  # otherwise (ablation=haptic_removed): TD-MPC2's own encoder
            torch.manual_seed(seed)
            encoder = FusedEncoder(obs_shapes(obs_space), cfg)
        super().__init__(obs_space, action_space, cfg, seed, device, encoder=encoder)

    @property
    def haptic_parameter_count(self) -> int:
        encoder = self.model._encoder
        if not isinstance(encoder, FusedEncoder):
            return 0
        return sum(p.numel() for m in (encoder.haptic, encoder.gate) for p in m.parameters())

    @torch.no_grad()
    def attention(self, obs: dict) -> np.ndarray | None:
        """The attention over the window for one observation (None without haptics)."""
        if not isinstance(self.model._encoder, FusedEncoder):
            return None
        self.encode_obs(obs)
        return self.model._encoder.last_attention[0].cpu().numpy()
