"""
The mirror loss of the symmetry-loss baseline (Yu, Turk & Liu, SIGGRAPH 2018), and a way to add the gradient of any
extra loss to a tensor that an unchanged training loop backpropagates through (no SB3 here).
"""

from __future__ import annotations

import math
import numbers

import torch as th


def check_weight(weight: float, name: str, *, maximum: float = math.inf, meaning: str = "") -> float:
    """
    A loss weight as a float; ``ValueError`` naming it unless it is a finite number from 0 to ``maximum``.

    :param weight: The weight as given
    :param name: Its parameter's name, for the message
    :param maximum: The largest weight taken
    :param meaning: What the bounds mean, for the message
    """
    real = not isinstance(weight, bool) and isinstance(weight, numbers.Real)
    if not real or not math.isfinite(weight) or not 0 <= weight <= maximum:
        bound = "" if maximum == math.inf else f" and at most {maximum:g}"
        raise ValueError(f"{name} must be a finite number >= 0{bound} ({meaning}), got {weight!r}")
    return float(weight)


def mirror_loss(outputs: th.Tensor, mirrored_outputs: th.Tensor, action_matrices: th.Tensor) -> th.Tensor:
    """
    ``mean (mu(F_g s) - G_g mu(s))^2`` over group elements, states and output entries: how far a network is from
    equivariance on a batch of states. Gradients flow through both terms.

    :param outputs: ``mu(s)``, shape (batch, dim)
    :param mirrored_outputs: ``mu(F_g s)`` for each element g, shape (n_elements, batch, dim)
    :param action_matrices: ``G_g`` for the same elements, shape (n_elements, dim, dim)
    :return: The scalar loss (zero for no elements)
    """
    if mirrored_outputs.shape[0] != action_matrices.shape[0]:
        raise ValueError(
            f"{mirrored_outputs.shape[0]} mirrored outputs but {action_matrices.shape[0]} action matrices; "
            "give one matrix per group element"
        )
    if mirrored_outputs.shape[0] == 0:
        return outputs.new_zeros(())
    expected = th.einsum("gij,bj->gbi", action_matrices.to(outputs.dtype), outputs)
    return (mirrored_outputs - expected).pow(2).mean()


class _AddLossGradient(th.autograd.Function):
    """Forward: the carrier, unchanged. Backward: the carrier's gradient passed through, and 1 for the loss."""

    @staticmethod
    def forward(ctx, carrier: th.Tensor, loss: th.Tensor) -> th.Tensor:
        ctx.loss_shape, ctx.loss_dtype = loss.shape, loss.dtype
        return carrier.clone()

    @staticmethod
    def backward(ctx, grad: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        return grad, th.ones(ctx.loss_shape, dtype=ctx.loss_dtype, device=grad.device)


def with_loss_gradient(carrier: th.Tensor, loss: th.Tensor) -> th.Tensor:
    """
    ``carrier`` with the same value, such that any backward pass through it also adds ``d loss / d theta`` to the
    gradients, exactly once and whatever gradient reaches the carrier (zero included). So an extra loss joins a
    training loop that cannot be changed, through a tensor its loss is known to depend on.

    :param carrier: A tensor the training loss is computed from
    :param loss: The scalar loss whose gradient to add
    """
    if loss.numel() != 1:
        raise ValueError(f"the added loss must be a scalar, got shape {tuple(loss.shape)}")
    return _AddLossGradient.apply(carrier, loss)
