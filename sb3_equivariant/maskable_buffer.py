"""
``SymmetricMaskableRolloutBuffer``: the augmentation baseline for sb3-contrib's MaskablePPO, whose minibatches carry
the action masks. Importing it needs sb3-contrib.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from sb3_contrib.common.maskable.buffers import MaskableRolloutBuffer

from sb3_equivariant.buffers import SymmetricRolloutBuffer


# SymmetricRolloutBuffer._get_samples extends the samples of the class after it, here MaskableRolloutBuffer's
class SymmetricMaskableRolloutBuffer(SymmetricRolloutBuffer, MaskableRolloutBuffer):  # type: ignore[misc]
    """
    MaskablePPO's rollout buffer whose every minibatch comes with its images under every non-identity group element,
    as ``SymmetricRolloutBuffer``'s, and the action masks permuted with the actions: the image of a sample has the
    mask ``P_g m``, under which its action ``P_g a`` is valid exactly when ``a`` is under ``m``. Use it through
    ``rollout_buffer_class=SymmetricMaskableRolloutBuffer`` (the ``augmented`` arm of ``compare --algo ppo_mask``).
    Takes ``SymmetricRolloutBuffer``'s arguments; ``Discrete`` actions only.
    """

    def _augmented(self, samples: Any, batch_inds: np.ndarray) -> dict[str, th.Tensor]:
        spec = self.group_spec
        masks = self.action_masks[batch_inds].reshape(-1, self.mask_dims)
        images = [spec.transform_mask(g, masks) for g in range(1, spec.order)]
        mirrored = th.cat([samples.action_masks, *map(self.to_torch, images)])
        return {**super()._augmented(samples, batch_inds), "action_masks": mirrored}
