"""
Batch renormalisation (Ioffe, 2017) whose statistics and affine map commute with a signed-permutation
representation, and ``RenormMLP``: an ``EquivariantMLP`` with such a layer before each of its maps, as CrossQ's networks
have (no SB3 here).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch as th
from torch import nn

from sb3_equivariant.groups import Representation
from sb3_equivariant.nn.mlp import EquivariantMLP


@dataclass(frozen=True)
class RenormSettings:
    """
    The settings of batch renormalisation, named and defaulted as in CrossQ.

    :param momentum: Rate at which the running statistics follow the batch statistics
    :param eps: Added to the variance before its square root
    :param warmup_steps: Training calls that normalise with the batch statistics alone; after them, the batch
        statistics are corrected towards the running ones (``r`` clipped to [1 / 3, 3], ``d`` to [-5, 5])
    """

    momentum: float = 0.01
    eps: float = 0.001
    warmup_steps: int = 100_000

    def as_dict(self) -> dict[str, float | int]:
        """The settings as keyword arguments."""
        return asdict(self)


def invariant_signs(rep: Representation) -> np.ndarray:
    """
    For each coordinate, its entry (+1 or -1) in the invariant vector of its orbit that has +1 on the orbit's first
    coordinate; 0 on every coordinate of an orbit that holds no invariant vector (some element maps a coordinate onto
    its own negative, directly or around the orbit).

    :param rep: A signed-permutation representation
    """
    orbits = rep.orbits()
    firsts = np.array([np.flatnonzero(orbits == label)[0] for label in orbits])
    # the sum of the matrices is |G| times the projector onto the invariant vectors: its column of an orbit's first
    # coordinate is |G| / |orbit| times that orbit's invariant vector, or zero; sums of +-1, so exact
    total = rep.matrices.sum(axis=0)
    return np.sign(np.round(total[np.arange(rep.dim), firsts]))


class EquivariantBatchRenorm(nn.Module):
    """
    Batch renormalisation of ``channels`` copies of a signed-permutation representation ``rep``, commuting with it in
    training mode (batch statistics) and in evaluation mode (running statistics), for every parameter setting.

    Statistics and affine parameters are kept per *field*: one orbit of coordinates of one channel (for the regular
    representation, the ``|G|`` copies of a hidden unit; for an observation, coordinates the group maps onto each
    other). A field's mean is that of its coordinates signed by ``invariant_signs``, which makes the mean of every
    coordinate the symmetrised one, ``mean over g of rho(g) m`` (zero on an orbit with no invariant vector), and its
    variance is that of its coordinates about that mean: the moments of the batch together with all its images under
    the group, unbiased as ``Tensor.var`` is. The scale is shared by a field's coordinates and the shift is signed as
    its mean. Between fields everything is as in CrossQ's ``BatchRenorm1d``: with the one-element group (every
    coordinate its own field) this is that layer.

    :param rep: Representation of one channel (signed permutations)
    :param channels: Copies of ``rep``; features are channel-major (feature ``c * rep.dim + i``)
    :param settings: Momentum, eps and warm-up steps
    :param affine: Whether the layer has a learnt scale and shift
    """

    field: th.Tensor
    sign: th.Tensor
    counts: th.Tensor
    ra_mean: th.Tensor
    ra_var: th.Tensor
    steps: th.Tensor

    #: Bounds of the renormalisation's correction, as in CrossQ: ``r`` in [1 / rmax, rmax], ``d`` in [-dmax, dmax]
    rmax = 3.0
    dmax = 5.0

    def __init__(
        self, rep: Representation, channels: int = 1, settings: RenormSettings | None = None, affine: bool = True
    ) -> None:
        super().__init__()
        if not rep.is_signed_permutation():
            raise ValueError(
                f"batch renormalisation needs a signed-permutation representation, and '{rep.name}' mixes coordinates: "
                "a per-coordinate scale does not commute with it; use a group whose matrices are signed permutations"
            )
        self.settings = settings if settings is not None else RenormSettings()
        self.rep_name, self.affine = rep.name, affine
        orbits = rep.orbits()
        n_orbits = int(orbits.max()) + 1 if rep.dim else 0
        self.num_features, self.n_fields = rep.dim * channels, n_orbits * channels
        field = (np.arange(channels)[:, None] * n_orbits + orbits[None]).reshape(-1)
        # how each feature reads its field's statistics and parameters: fixed by the group, so not in the state_dict
        signs, counts = np.tile(invariant_signs(rep), channels), np.bincount(field, minlength=self.n_fields)
        self.register_buffer("field", th.as_tensor(field, dtype=th.long), persistent=False)
        self.register_buffer("sign", th.as_tensor(signs, dtype=th.float32), persistent=False)
        self.register_buffer("counts", th.as_tensor(counts, dtype=th.float32), persistent=False)
        self.register_buffer("ra_mean", th.zeros(self.n_fields))
        self.register_buffer("ra_var", th.ones(self.n_fields))
        self.register_buffer("steps", th.tensor(0, dtype=th.long))
        self.scale = nn.Parameter(th.ones(self.n_fields))
        self.bias = nn.Parameter(th.zeros(self.n_fields))

    def _per_field(self, values: th.Tensor) -> th.Tensor:
        """The mean over each field's coordinates of per-coordinate values (num_features,)."""
        return values.new_zeros(self.n_fields).index_add(0, self.field, values) / self.counts

    def _batch_moments(self, x: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """The field means and variances of a batch (with all its images under the group)."""
        mean = self._per_field(x.mean(dim=0) * self.sign)
        deviation = x - mean[self.field] * self.sign
        return mean, self._per_field((deviation * deviation).sum(dim=0) / (x.shape[0] - 1))

    def _training_moments(self, x: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """The moments a training call normalises with, after updating the running ones."""
        batch_mean, batch_var = self._batch_moments(x)
        mean, var = batch_mean, batch_var
        if self.steps > self.settings.warmup_steps:
            running_std = (self.ra_var + self.settings.eps).sqrt()
            r = ((batch_var + self.settings.eps).sqrt() / running_std).detach().clamp(1 / self.rmax, self.rmax)
            d = ((batch_mean - self.ra_mean) / running_std).detach().clamp(-self.dmax, self.dmax)
            mean, var = batch_mean - d * batch_var.sqrt() / r, batch_var / r**2
        momentum = self.settings.momentum
        self.ra_mean += momentum * (batch_mean.detach() - self.ra_mean)
        self.ra_var += momentum * (batch_var.detach() - self.ra_var)
        self.steps += 1
        return mean, var

    def forward(self, x: th.Tensor) -> th.Tensor:
        """
        Normalise a batch (batch, num_features).

        :param x: Input features
        """
        if x.dim() != 2 or x.shape[1] != self.num_features:
            raise ValueError(f"batch renormalisation takes (batch, {self.num_features}) inputs, got {tuple(x.shape)}")
        if self.training and x.shape[0] < 2:
            raise ValueError("batch renormalisation in training mode needs a batch of at least 2 (its variance)")
        mean, var = self._training_moments(x) if self.training else (self.ra_mean, self.ra_var)
        x = (x - mean[self.field] * self.sign) / (var[self.field] + self.settings.eps).sqrt()
        if self.affine:
            x = self.scale[self.field] * x + self.bias[self.field] * self.sign
        return x

    def extra_repr(self) -> str:
        s = self.settings
        return (
            f"{self.rep_name}, num_features={self.num_features}, fields={self.n_fields}, momentum={s.momentum}, "
            f"warmup_steps={s.warmup_steps}, affine={self.affine}"
        )


class RenormMLP(EquivariantMLP):
    """
    ``EquivariantMLP`` with an ``EquivariantBatchRenorm`` before each of its maps (the input's, each hidden layer's
    and, with ``rep_out``, the output map's), as CrossQ's networks have ``BatchRenorm1d`` before each linear layer.
    Takes ``EquivariantMLP``'s arguments plus the renormalisation's.

    :param settings: Momentum, eps and warm-up steps of every renormalisation
    """

    def __init__(self, *args, settings: RenormSettings | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.norms = nn.ModuleList(EquivariantBatchRenorm(layer.rep_in, layer.in_channels, settings) for layer in self.layers)

    def forward(self, x: th.Tensor) -> th.Tensor:
        return self.apply_maps(x, self.activation, self.n_activations, before=list(self.norms))
