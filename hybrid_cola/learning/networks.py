"""The policy networks' kinds: rsl_rl's MLP, and a small Transformer encoder over the observation history.

A history observation is flat, (B, T * F) float32: T frames of F numbers, oldest first, the current
frame last (`observations.History`; the student's frame is `observations.proprio_frame`, F = 107,
whose goal command and force estimate are part of every frame, so the student observation has no
part outside the history). The transformer reads it as T tokens:

    normalise (B, T*F) -> frames (B, T, F) -> linear embedding (B, T, d_model) + learned positional
    embedding (T, d_model) -> `num_layers` pre-LayerNorm encoder blocks (multi-head self-attention
    over all T tokens, then a feed-forward layer) -> LayerNorm -> current token (B, d_model)
    -> linear head (B, action_dim)

The last block (the readout) computes the current token only, the only one read: its query
attends to all T tokens' keys and values, and its feed-forward layer (width `readout_ff_dim`) runs
once per sample, where the earlier blocks' (width `ff_dim`) run on every token. So the parameters
sit in the readout: 256 / 3840 give the MLP student's parameter count (0.79x) at about a fifth of
the training cost of two blocks of 2048 (`docs/learning.md`).

No dropout: the network is the same function in training and evaluation mode. The attention is
written out (matmul, softmax), so the ONNX export is the same computation. `TransformerModel` is
the rsl_rl model (class_name "hybrid_cola.learning.networks:TransformerModel"); `policy.PolicyNetwork`
builds the same modules from a policy file, so their state dicts are interchangeable:
`obs_normalizer.*`, `encoder.*`, `mlp.0.*` (the head; rsl_rl's name for the layers after the latent).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from rsl_rl.models import MLPModel
from rsl_rl.utils import resolve_nn_activation
from torch import nn

from hybrid_cola.types import NETWORK_KINDS

__all__ = ["NETWORK_KINDS", "TransformerSizes", "HistoryEncoder", "linear_head", "TransformerModel"]

TRANSFORMER_CLASS = "hybrid_cola.learning.networks:TransformerModel"


@dataclass(frozen=True)
class TransformerSizes:
    """Sizes of the history transformer. ff_dim: width of the feed-forward layer of the blocks that
    compute every token; readout_ff_dim: the last block's, which computes the current token only
    (with one layer, the only block is the readout). The defaults give 573 089 parameters on 25
    frames of 107, 0.79x the (256, 128, 64) MLP student's."""

    d_model: int = 64
    num_heads: int = 4
    num_layers: int = 2
    ff_dim: int = 256
    readout_ff_dim: int = 3840

    def __post_init__(self) -> None:
        for name in ("d_model", "num_heads", "num_layers", "ff_dim", "readout_ff_dim"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 100_000:
                raise ValueError(f"TransformerSizes.{name} must be an integer in [1, 100000], got {value!r}")
        if self.d_model % self.num_heads:
            raise ValueError(f"TransformerSizes.d_model {self.d_model} must be a multiple of num_heads {self.num_heads}")

    def to_dict(self) -> dict:
        return {"d_model": self.d_model, "num_heads": self.num_heads, "num_layers": self.num_layers,
                "ff_dim": self.ff_dim, "readout_ff_dim": self.readout_ff_dim}


class EncoderBlock(nn.Module):
    """x + attention(LN(x)), then x + FF(LN(x)) (pre-LayerNorm). tokens (B, T, d) -> (B, T, d), or
    (B, 1, d) for the last token only (`last_only`: its query attends to all T tokens)."""

    def __init__(self, d_model: int, num_heads: int, ff_dim: int, activation: str):
        super().__init__()
        self.num_heads, self.head_dim = num_heads, d_model // num_heads
        self.norm_attn = nn.LayerNorm(d_model)
        self.qkv = nn.Linear(d_model, 3 * d_model)
        self.attn_out = nn.Linear(d_model, d_model)
        self.norm_ff = nn.LayerNorm(d_model)
        self.ff = nn.Sequential(nn.Linear(d_model, ff_dim), resolve_nn_activation(activation), nn.Linear(ff_dim, d_model))

    def forward(self, x: torch.Tensor, last_only: bool = False) -> torch.Tensor:
        batch, tokens, d_model = x.shape
        qkv = self.qkv(self.norm_attn(x)).reshape(batch, tokens, 3, self.num_heads, self.head_dim)
        q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)  # each (B, heads, T, head_dim)
        if last_only:
            q, x = q[:, :, -1:], x[:, -1:]
        weights = torch.softmax(q @ k.transpose(-2, -1) / math.sqrt(self.head_dim), dim=-1)
        attended = (weights @ v).transpose(1, 2).reshape(batch, q.shape[2], d_model)
        x = x + self.attn_out(attended)
        return x + self.ff(self.norm_ff(x))


class HistoryEncoder(nn.Module):
    """Flat normalised history (B, num_frames * frame_dim), oldest frame first -> the encoded current
    frame (B, d_model) (module docstring)."""

    def __init__(self, frame_dim: int, num_frames: int, sizes: TransformerSizes, activation: str):
        super().__init__()
        self.frame_dim, self.num_frames = frame_dim, num_frames
        self.embed = nn.Linear(frame_dim, sizes.d_model)
        self.position = nn.Parameter(0.02 * torch.randn(num_frames, sizes.d_model))
        widths = [sizes.ff_dim] * (sizes.num_layers - 1) + [sizes.readout_ff_dim]
        self.blocks = nn.ModuleList(EncoderBlock(sizes.d_model, sizes.num_heads, width, activation) for width in widths)
        self.norm = nn.LayerNorm(sizes.d_model)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = self.embed(obs.reshape(obs.shape[0], self.num_frames, self.frame_dim)) + self.position
        last = len(self.blocks) - 1
        for i, block in enumerate(self.blocks):
            x = block(x, last_only=i == last)
        return self.norm(x[:, -1])


def linear_head(in_dim: int, out_dim: int) -> nn.Sequential:
    """The output layer (its parameters are `0.weight`, `0.bias`)."""
    return nn.Sequential(nn.Linear(in_dim, out_dim))


class TransformerModel(MLPModel):
    """rsl_rl model: rsl_rl's `MLPModel` (observation normaliser, output distribution, interface)
    with `HistoryEncoder` computing the latent and a linear head as its `mlp`.

    The observation set must be one history group of `num_frames` frames, (B, num_frames * F).
    """

    def __init__(self, obs, obs_groups: dict[str, list[str]], obs_set: str, output_dim: int, num_frames: int,
                 d_model: int = 64, num_heads: int = 4, num_layers: int = 2, ff_dim: int = 256,
                 readout_ff_dim: int = 3840, activation: str = "elu", obs_normalization: bool = False, distribution_cfg: dict | None = None):
        sizes = TransformerSizes(d_model, num_heads, num_layers, ff_dim, readout_ff_dim)
        self._latent_dim = d_model
        super().__init__(obs, obs_groups, obs_set, output_dim, hidden_dims=(d_model,), activation=activation,
                         obs_normalization=obs_normalization, distribution_cfg=distribution_cfg)
        if len(self.obs_groups) != 1 or num_frames < 1 or self.obs_dim % num_frames:
            raise ValueError(f"TransformerModel: needs one history group of {num_frames} frames, got groups "
                             f"{self.obs_groups} of {self.obs_dim} numbers")
        self.encoder = HistoryEncoder(self.obs_dim // num_frames, num_frames, sizes, activation)
        self.mlp = linear_head(d_model, self.distribution.input_dim if self.distribution is not None else output_dim)
        if self.distribution is not None:
            self.distribution.init_mlp_weights(self.mlp)

    def get_latent(self, obs, masks=None, hidden_state=None) -> torch.Tensor:
        """The encoded current frame (B, d_model) of the normalised history."""
        return self.encoder(super().get_latent(obs, masks, hidden_state))

    def _get_latent_dim(self) -> int:
        return self._latent_dim

    def as_jit(self) -> nn.Module:
        raise NotImplementedError("TransformerModel: export a policy file with hybrid_cola.learning.policy.export_onnx")

    as_onnx = as_jit
