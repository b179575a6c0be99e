"""``EquivCnnExtractor``: SB3's features extractor for images, equivariant to an image group (plain without one)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.preprocessing import is_image_space_channels_first
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from sb3_equivariant.groups import GroupLike, Representation, resolve_group
from sb3_equivariant.groups.image import ImageGroupSpec
from sb3_equivariant.nn.conv import Conv, EquivariantCNN, MaxPool

#: SB3's ``NatureCNN`` (Mnih et al. 2015) as layers, for Atari-sized frames (at least 36 x 36)
NATURE_LAYERS: tuple[Conv | MaxPool, ...] = (Conv(32, 8, 4), Conv(64, 4, 2), Conv(64, 3, 1))
NATURE_FEATURES = 512
#: The small CNN MiniGrid's documentation trains SB3 agents with, for small grids such as its 7 x 7 view
SMALL_GRID_LAYERS: tuple[Conv | MaxPool, ...] = (Conv(16, 2), MaxPool(2), Conv(32, 2), Conv(64, 2))
SMALL_GRID_FEATURES = 128
#: The smallest image side ``NatureCNN``'s layers fit
NATURE_MIN_SIZE = 36

LayerLike = Conv | MaxPool | Sequence[Any]


def as_layer(layer: LayerLike) -> Conv | MaxPool:
    """
    A layer as given: ``Conv`` or ``MaxPool``, or as YAML writes one, ``[channels, kernel, stride, padding]`` (stride
    and padding optional) or ``["max", kernel, stride]`` (stride optional).

    :param layer: The layer
    """
    if isinstance(layer, (Conv, MaxPool)):
        return layer
    items = list(layer) if isinstance(layer, (list, tuple)) else []
    if items and items[0] == "max" and 2 <= len(items) <= 3 and all(isinstance(i, int) for i in items[1:]):
        return MaxPool(*items[1:])
    if 2 <= len(items) <= 4 and all(isinstance(i, int) and not isinstance(i, bool) for i in items):
        return Conv(*items)
    raise ValueError(
        f"a CNN layer is Conv(channels, kernel, stride, padding), MaxPool(kernel, stride), [channels, kernel, stride, "
        f"padding] or ['max', kernel, stride], not {layer!r}"
    )


def trivial_image_group(n_channels: int) -> tuple[np.ndarray, Representation]:
    """The grid matrices and channel representation of the one-element group: the plain network."""
    return np.eye(2)[None], Representation(np.eye(n_channels)[None], np.zeros((1, 1), dtype=np.int64), "channels")


class EquivCnnExtractor(BaseFeaturesExtractor):
    """
    Image features for SB3 policies: ``EquivariantCNN`` (convolutions tied to the group's moves of the pixel grid and
    channels, and a last convolution over the whole map in place of ``Flatten`` and ``Linear``) into ``features_dim``
    features, channels of the group's regular representation. Without a group it is the plain CNN of the same layers,
    the baseline an equivariant one is compared with at equal width. The default layers are ``NatureCNN``'s (512
    features) for images of at least 36 x 36 pixels, and MiniGrid's small CNN (128 features) for smaller ones.

    :param observation_space: The image space, channels first (SB3's ``VecTransposeImage`` makes them so) or last
    :param features_dim: Output features (a multiple of the group order)
    :param layers: ``Conv`` and ``MaxPool`` layers (see ``as_layer``)
    :param group: The image group (a registry name, an ``ImageGroupSpec`` or its record); ``None``: none, plain
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        features_dim: int | None = None,
        layers: Sequence[LayerLike] | None = None,
        group: GroupLike | None = None,
    ) -> None:
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 3:
            raise ValueError(f"EquivCnnExtractor takes images (C, H, W) or (H, W, C), not {observation_space}")
        shape = observation_space.shape
        if group is None:
            channels_first = is_image_space_channels_first(observation_space)
            channels = shape[0] if channels_first else shape[-1]
            grid, rep = trivial_image_group(channels)
        else:
            spec = resolve_group(group, who="EquivCnnExtractor", rotations=False)
            if not isinstance(spec, ImageGroupSpec):
                raise ValueError(f"EquivCnnExtractor needs an image group (ImageGroupSpec), and '{spec.name}' is not one")
            channels_first = spec.layout(shape) == "chw"
            grid, rep = spec.grid.matrices, spec.channels
        image = tuple(shape) if channels_first else (shape[2], shape[0], shape[1])
        small = min(image[1:]) < NATURE_MIN_SIZE
        default = SMALL_GRID_LAYERS if small else NATURE_LAYERS
        chosen = [as_layer(layer) for layer in layers] if layers is not None else default
        features = features_dim if features_dim is not None else (SMALL_GRID_FEATURES if small else NATURE_FEATURES)
        cnn = EquivariantCNN(grid, rep, image, chosen, features)  # type: ignore[arg-type]
        super().__init__(observation_space, features)
        self.cnn, self.channels_first = cnn, channels_first

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return self.cnn(observations if self.channels_first else observations.permute(0, 3, 1, 2))
