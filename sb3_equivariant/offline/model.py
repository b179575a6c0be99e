"""
``DecisionTransformer``: a GPT-style Decision Transformer, exactly equivariant to a group of the environment.

With the trivial group it is the standard Decision Transformer (Chen et al., 2021). With a non-trivial group every
hidden feature is a channel of the regular representation and every map commutes with the group:

- return-to-go embeds as an invariant (the same value in all |G| slots of a channel), states with ``F`` and actions
  with ``G`` into regular features (``EquivariantMaps``);
- attention: queries, keys and values are equivariant maps and heads hold whole channels, so every score is a dot
  product of two vectors permuted alike, hence invariant; the attended values are then equivariant;
- LayerNorm's mean and variance over a token are invariant and its gain and shift are shared by the |G| slots of a
  channel; GELU acts point-wise; the action head maps back to ``G`` (tanh for ``Box``, logits for ``Discrete``).

So transforming every state and action of a trajectory by ``g`` (returns-to-go unchanged) transforms every predicted
action by ``g``, for every weight setting.
"""

from __future__ import annotations

import math

import torch as th
from torch import nn
from torch.nn import functional as F

from sb3_equivariant.groups import GroupSpec
from sb3_equivariant.nn import AffineSpec, EquivariantMaps, hidden_channels

#: GPT-2's initialisation: weights N(0, 0.02^2), zero biases
INIT_STD = 0.02


class DecisionTransformer(nn.Module):
    """
    Decision Transformer over interleaved (return-to-go, state, action) tokens, causal, no positional encoding unless
    ``max_timestep`` is given (then a learned timestep embedding, invariant, is added to each token).

    :param group: The environment's group (``GroupSpec.trivial_group`` for the standard DT)
    :param hidden: Hidden units per token (a multiple of the group order)
    :param n_layers: Transformer blocks
    :param n_heads: Attention heads (``hidden / |G|`` must be a multiple)
    :param dropout: Dropout on embeddings, attention weights and residual branches
    :param max_timestep: Number of timesteps the timestep embedding covers, or ``None`` for none
    """

    def __init__(
        self,
        group: GroupSpec,
        *,
        hidden: int = 128,
        n_layers: int = 3,
        n_heads: int = 1,
        dropout: float = 0.1,
        max_timestep: int | None = None,
    ) -> None:
        super().__init__()
        channels = hidden_channels(hidden, group.order)
        if n_layers < 1 or n_heads < 1 or channels % n_heads:
            raise ValueError(
                f"n_layers={n_layers}, n_heads={n_heads}: need at least one of each, and the {channels} channels "
                f"(hidden {hidden} / group order {group.order}) must split evenly into heads, whole channels each"
            )
        self.group, self.hidden, self.channels = group, hidden, channels
        self.n_layers, self.n_heads, self.dropout = n_layers, n_heads, dropout
        self.discrete = group.action_type == "discrete"
        regular = group.regular

        def spec(rep_in, rep_out, c_in: int, c_out: int) -> AffineSpec:
            # GPT-2's N(0, 0.02^2): the variance gain**2 / max(fan_in, fan_out) of EquivariantMaps
            fan = max(c_in * rep_in.dim, c_out * rep_out.dim)
            return AffineSpec(rep_in, rep_out, c_in, c_out, gain=INIT_STD * math.sqrt(fan))

        specs = [
            spec(group.trivial, regular, 1, channels),  # return-to-go
            spec(group.obs, regular, 1, channels),  # state
            spec(group.action, regular, 1, channels),  # action (one-hot for Discrete)
        ]
        for _ in range(n_layers):
            specs += [
                spec(regular, regular, channels, 3 * channels),  # queries, keys, values
                spec(regular, regular, channels, channels),  # attention output
                spec(regular, regular, channels, 4 * channels),  # MLP in
                spec(regular, regular, 4 * channels, channels),  # MLP out
            ]
        specs.append(spec(regular, group.action, channels, 1))  # action head
        self.maps = EquivariantMaps(specs)
        # LayerNorm gain and shift per channel, shared by its |G| slots: embedding, 2 per block, final
        self.norms = nn.Parameter(th.stack([th.ones(2 + 2 * n_layers, channels), th.zeros(2 + 2 * n_layers, channels)], 1))
        self.timestep_embedding = None
        if max_timestep is not None:
            self.timestep_embedding = nn.Embedding(max_timestep, channels)
            nn.init.normal_(self.timestep_embedding.weight, 0.0, INIT_STD)
        self.drop = nn.Dropout(dropout)

    @property
    def action_dim(self) -> int:
        """Size of an action (the number of actions for ``Discrete``)."""
        return self.group.action_dim

    def _channels_to_features(self, x: th.Tensor) -> th.Tensor:
        """Per-channel values (..., channels) to invariant features (..., channels * |G|)."""
        return x.repeat_interleave(self.group.order, dim=-1)

    def forward(
        self,
        states: th.Tensor,
        actions: th.Tensor,
        returns_to_go: th.Tensor,
        timesteps: th.Tensor | None = None,
        mask: th.Tensor | None = None,
    ) -> th.Tensor:
        """
        Predict the action at every step of a context.

        :param states: (batch, K, obs_dim), already normalised
        :param actions: (batch, K, action_dim) in [-1, 1] for ``Box``; (batch, K) action indices for ``Discrete``
            (padding and the not-yet-taken last action may hold anything: the prediction at step t sees actions < t)
        :param returns_to_go: (batch, K, 1), already scaled
        :param timesteps: (batch, K) integer timesteps (used only with a timestep embedding)
        :param mask: (batch, K), 1 for real steps and 0 for padding (default: all real)
        :return: (batch, K, action_dim): tanh actions for ``Box``, logits for ``Discrete``
        """
        batch, k = states.shape[:2]
        weights = self.maps.weights()
        norms = self._channels_to_features(self.norms)  # (n_norms, 2, hidden)
        if self.discrete:
            actions = F.one_hot(actions.long().clamp(0, self.action_dim - 1), self.action_dim).to(states.dtype)
        tokens = th.stack(
            [F.linear(x, *weights[i]) for i, x in enumerate((returns_to_go, states, actions))], dim=2
        )  # (batch, K, 3, hidden)
        if self.timestep_embedding is not None:
            if timesteps is None:
                raise ValueError("this DecisionTransformer has a timestep embedding: pass timesteps")
            tokens = tokens + self._channels_to_features(self.timestep_embedding(timesteps.long()))[:, :, None]
        x = tokens.reshape(batch, 3 * k, self.hidden)
        x = self.drop(F.layer_norm(x, (self.hidden,), norms[0, 0], norms[0, 1]))

        # causal attention over real tokens; a finite fill keeps all-padding rows (left padding) finite
        allowed = th.ones(3 * k, 3 * k, dtype=th.bool, device=x.device).tril()[None]
        if mask is not None:
            allowed = allowed & mask.bool().repeat_interleave(3, dim=1)[:, None, :]
        attn_mask = th.zeros(allowed.shape, dtype=x.dtype, device=x.device).masked_fill(~allowed, -1e9)[:, None]
        heads, head_dim = self.n_heads, self.hidden // self.n_heads
        dropout = self.dropout if self.training else 0.0
        for layer in range(self.n_layers):
            qkv, out, fc1, fc2 = weights[3 + 4 * layer : 7 + 4 * layer]
            h = F.layer_norm(x, (self.hidden,), norms[1 + 2 * layer, 0], norms[1 + 2 * layer, 1])
            q, k_, v = F.linear(h, *qkv).view(batch, 3 * k, 3, heads, head_dim).permute(2, 0, 3, 1, 4)
            h = F.scaled_dot_product_attention(q, k_, v, attn_mask=attn_mask, dropout_p=dropout)
            x = x + self.drop(F.linear(h.transpose(1, 2).reshape(batch, 3 * k, self.hidden), *out))
            h = F.layer_norm(x, (self.hidden,), norms[2 + 2 * layer, 0], norms[2 + 2 * layer, 1])
            x = x + self.drop(F.linear(F.gelu(F.linear(h, *fc1)), *fc2))
        x = F.layer_norm(x, (self.hidden,), norms[-1, 0], norms[-1, 1])
        prediction = F.linear(x.view(batch, k, 3, self.hidden)[:, :, 1], *weights[-1])  # from the state tokens
        return prediction if self.discrete else th.tanh(prediction)

    def config(self) -> dict:
        """The constructor's arguments except the group (for checkpoints)."""
        return {
            "hidden": self.hidden,
            "n_layers": self.n_layers,
            "n_heads": self.n_heads,
            "dropout": self.dropout,
            "max_timestep": None if self.timestep_embedding is None else self.timestep_embedding.num_embeddings,
        }
