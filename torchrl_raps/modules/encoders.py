"""Observation encoders: a DreamerV2-style conv net for pixels, RAD's pixel encoder (the authors'
SAC), an MLP for state vectors, and a wrapper that feeds a network several observation entries
concatenated."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torchrl.modules import MLP

__all__ = ["CatInputs", "ConvEncoder", "RADEncoder", "RADHead", "StateEncoder"]


def _conv_out(size: int, kernel: int, stride: int) -> int:
    return (size - kernel) // stride + 1


class ConvEncoder(nn.Module):
    """DreamerV2's image encoder: 4 conv layers (kernel 4, stride 2, ELU).

    The layers have ``channels * [1, 2, 4, 8]`` channels.

    A 64x64 image becomes ``8 * channels`` channels of 2x2, flattened: a 1024-dim embedding for the
    default ``channels=32``. ``uint8`` pixels (``0..255``) are scaled to ``[0, 1]``; floating pixels
    are taken as already in ``[0, 1]`` (what TorchRL's ``ToTensorImage`` writes); both are then
    centred by ``-0.5``. Any leading batch dims are accepted:
    ``(*batch, C, H, W) -> (*batch, out_features)``.

    Args:
        in_channels: image channels.
        channels: channels of the first layer (doubled at each of the next three).
        image_size: side of the square input image.
        activation: activation class after every conv layer.

    Examples:
        >>> encoder = ConvEncoder()
        >>> pixels = torch.zeros(2, 5, 3, 64, 64, dtype=torch.uint8)
        >>> encoder(pixels).shape
        torch.Size([2, 5, 1024])
    """

    def __init__(
        self,
        in_channels: int = 3,
        channels: int = 32,
        *,
        image_size: int = 64,
        activation: type[nn.Module] = nn.ELU,
    ) -> None:
        super().__init__()
        kernel, stride = 4, 2
        size = image_size
        layers: list[nn.Module] = []
        width = in_channels
        for mult in (1, 2, 4, 8):
            size = _conv_out(size, kernel, stride)
            if size < 1:
                raise ValueError(
                    f"image_size={image_size} is too small for 4 conv layers (kernel 4, stride 2)"
                )
            layers += [nn.Conv2d(width, channels * mult, kernel, stride), activation()]
            width = channels * mult
        self.net = nn.Sequential(*layers)
        self.in_shape = (in_channels, image_size, image_size)
        self.out_features = width * size * size

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        batch = pixels.shape[:-3]
        x = _scaled_pixels(pixels, self.in_shape, "ConvEncoder") - 0.5
        return self.net(x).reshape(*batch, self.out_features)


def _scaled_pixels(pixels: torch.Tensor, in_shape: tuple[int, ...], name: str) -> torch.Tensor:
    """``(*batch, C, H, W)`` pixels as floats in ``[0, 1]``, shaped ``(-1, C, H, W)``."""
    if (
        not isinstance(pixels, torch.Tensor)
        or pixels.ndim < 3
        or tuple(pixels.shape[-3:]) != in_shape
    ):
        got = tuple(pixels.shape) if isinstance(pixels, torch.Tensor) else type(pixels).__name__
        raise ValueError(
            f"{name} expects pixels of shape (*batch, {', '.join(map(str, in_shape))}), got {got}"
        )
    if pixels.dtype == torch.uint8:
        x = pixels.float() / 255.0
    elif pixels.is_floating_point():
        x = pixels
    else:
        raise ValueError(f"{name} expects uint8 or floating pixels, got dtype {pixels.dtype}")
    return x.reshape(-1, *in_shape)


class RADHead(nn.Module):
    """RAD's encoder head: ``Linear(in_features, feature_dim)``, ``LayerNorm``, then ``tanh``
    (the critic's) or nothing (the actor's, ``tanh=False``).

    Examples:
        >>> head = RADHead(20, 50)
        >>> out = head(torch.randn(4, 20))
        >>> out.shape, bool(out.abs().le(1).all())
        (torch.Size([4, 50]), True)
    """

    def __init__(self, in_features: int, feature_dim: int = 50, *, tanh: bool = True) -> None:
        super().__init__()
        self.fc = nn.Linear(in_features, feature_dim)
        self.ln = nn.LayerNorm(feature_dim)
        self.tanh = tanh
        self.out_features = feature_dim

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        out = self.ln(self.fc(features))
        return torch.tanh(out) if self.tanh else out


class RADEncoder(nn.Module):
    """RAD's pixel encoder, as the authors' RAPS SAC ran it (``rad/rad/encoder.py``).

    ``num_layers`` 3x3 conv layers of ``num_filters`` channels (the first with stride 2, the
    others 1, no padding), each followed by a ReLU; the flattened features go through a
    :class:`RADHead` (``feature_dim`` units, LayerNorm, tanh). :meth:`features` is the conv part
    alone, which the authors' actor shares (detached) under a head of its own. ``uint8`` pixels are
    scaled to ``[0, 1]``; floating pixels are taken as already there. The convs get the authors'
    delta-orthogonal init and the head's linear layer an orthogonal one.
    ``(*batch, C, H, W) -> (*batch, feature_dim)``.

    Args:
        in_channels: image channels (12 for 4 stacked RGB frames).
        image_size: side of the square input image (64 in the paper's SAC).
        feature_dim: size of the embedding.
        num_layers: conv layers.
        num_filters: channels of every conv layer.

    Examples:
        >>> encoder = RADEncoder(12)
        >>> pixels = torch.zeros(2, 12, 64, 64, dtype=torch.uint8)
        >>> encoder.features(pixels).shape, encoder(pixels).shape
        (torch.Size([2, 20000]), torch.Size([2, 50]))
    """

    def __init__(
        self,
        in_channels: int,
        image_size: int = 64,
        *,
        feature_dim: int = 50,
        num_layers: int = 4,
        num_filters: int = 32,
    ) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        size, width = image_size, in_channels
        for layer in range(num_layers):
            stride = 2 if layer == 0 else 1
            size = _conv_out(size, 3, stride)
            if size < 1:
                raise ValueError(f"image_size={image_size} is too small for {num_layers} convs")
            layers += [nn.Conv2d(width, num_filters, 3, stride), nn.ReLU()]
            width = num_filters
        self.convs = nn.Sequential(*layers, nn.Flatten(-3))
        self.in_shape = (in_channels, image_size, image_size)
        self.conv_features = width * size * size
        self.head = RADHead(self.conv_features, feature_dim)
        self.out_features = feature_dim
        self.apply(rad_weight_init)

    def features(self, pixels: torch.Tensor) -> torch.Tensor:
        """The flattened conv features, ``(*batch, conv_features)``."""
        batch = pixels.shape[:-3]
        x = _scaled_pixels(pixels, self.in_shape, "RADEncoder")
        return self.convs(x).reshape(*batch, self.conv_features)

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(pixels))


def rad_weight_init(module: nn.Module) -> None:
    """The authors' RAD init: orthogonal linear weights, delta-orthogonal convs, zero biases."""
    if isinstance(module, nn.Linear):
        nn.init.orthogonal_(module.weight)
        nn.init.zeros_(module.bias)
    elif isinstance(module, nn.Conv2d):
        with torch.no_grad():
            module.weight.zero_()
            module.bias.zero_()
            mid = module.weight.shape[2] // 2
            nn.init.orthogonal_(module.weight[:, :, mid, mid], nn.init.calculate_gain("relu"))


class StateEncoder(nn.Module):
    """An MLP embedding of a state vector, activated at every layer (the output included).

    ``num_layers`` hidden layers of ``hidden`` units, then a layer to ``out_features``, each
    followed by ``activation``; ``(*batch, in_features) -> (*batch, out_features)``.

    Args:
        in_features: size of the state vector.
        out_features: size of the embedding.
        hidden: units of the hidden layers (an int, or one per layer).
        num_layers: number of hidden layers (0: a single activated linear layer).
        activation: activation class.

    Examples:
        >>> encoder = StateEncoder(18, 64, hidden=32, num_layers=1)
        >>> encoder(torch.zeros(4, 18)).shape
        torch.Size([4, 64])
    """

    def __init__(
        self,
        in_features: int,
        out_features: int = 256,
        *,
        hidden: int | Sequence[int] = 256,
        num_layers: int = 2,
        activation: type[nn.Module] = nn.ELU,
    ) -> None:
        super().__init__()
        if num_layers < 0:
            raise ValueError(f"num_layers must be >= 0, got {num_layers}")
        num_cells = [hidden] * num_layers if isinstance(hidden, int) else list(hidden)
        self.net = MLP(
            in_features=in_features,
            out_features=out_features,
            num_cells=num_cells,
            activation_class=activation,
            activate_last_layer=True,
        )
        self.in_features = in_features
        self.out_features = out_features

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        if (
            not isinstance(observation, torch.Tensor)
            or observation.ndim < 1
            or observation.shape[-1] != self.in_features
        ):
            got = (
                tuple(observation.shape)
                if isinstance(observation, torch.Tensor)
                else type(observation).__name__
            )
            raise ValueError(
                f"StateEncoder expects observations of shape (*batch, {self.in_features}), got "
                f"{got}"
            )
        return self.net(observation)


class CatInputs(nn.Module):
    """Run ``module`` on its inputs concatenated on the last dim: ``forward(*tensors)``.

    A :class:`~tensordict.nn.TensorDictModule` calls its network with one tensor per ``in_key``;
    this lets a single-input network read several observation entries (an observation and a desired
    goal, say), as TorchRL's :class:`~torchrl.envs.CatTensors` does for an env.

    Examples:
        >>> net = CatInputs(nn.Linear(5, 2))
        >>> net(torch.zeros(4, 3), torch.zeros(4, 2)).shape
        torch.Size([4, 2])
    """

    def __init__(self, module: nn.Module) -> None:
        super().__init__()
        self.module = module

    def forward(self, *tensors: torch.Tensor) -> torch.Tensor:
        return self.module(tensors[0] if len(tensors) == 1 else torch.cat(tensors, -1))
