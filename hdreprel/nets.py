"""The torch modules of an option agent: the image pre-processor and the Q-network on top of it.

``ImageEncoder`` is the paper's input pre-processor (Table I: 2 conv layers, kernel 4, stride 1,
ReLU); it turns the small grayscale image into the latent embedding that stands for the
``img:`` literals. ``QNetwork`` joins that embedding with the option's selected part of the
object vector (the merge module's output) and maps it through an MLP to one Q-value per action.
The end-to-end DQN baseline is the same ``QNetwork`` fed the whole vector.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

ImageShape = tuple[int, int, int]
"""``(channels, height, width)`` of one image."""


class ImageEncoder(nn.Module):
    """Conv layers (stride 1, no padding, ReLU) and a flatten: ``(B, C, H, W)`` -> ``(B, out_dim)``.

    The default widths (16, 32) are small on purpose: the images are 8x8 (taxi) and 10x10
    (Craftworld) with three grey levels, so two 4x4 layers already see most of the image
    (receptive field 7x7) and there is little to detect; wider layers (Atari's 32/64) would
    multiply the cost of every update, which is what training speed is bound by, for no
    representational gain on maps this small. The paper gives the kernel, the stride and the
    depth (Table I) but no widths.

    ``out_dim`` comes from a dry forward pass on a zero image of ``image_shape``, so no layer
    size is written down by hand. The embedding is flattened in (row, col, channel) order.

    How a layer is computed (the result is the convolution either way; ``reference_forward``
    is the textbook version that tests compare against): on images this small, a native
    convolution call costs far more in fixed overhead than in arithmetic (oneDNN: ~60 µs per
    call even for one image), so a layer is instead written as *im2col*: one ``index_select``
    with a precomputed index gathers every k x k patch into a matrix, and one matrix product
    with the kernel does the rest (measured, one thread, a whole double-DQN update: taxi
    +20-25%, greedy ``act`` 2.5x faster). That wins while the patch matrix stays small; a layer
    whose patch matrix would be more than ``_MAX_PATCH_GROWTH`` times its input (Craftworld's
    second layer: 5.2x; taxi's: 2.6x) and that needs a gradient for its input (any layer but
    the first, which reads the image) keeps the native convolution, which is faster there
    (Craftworld update: im2col -12%).
    """

    def __init__(
        self, image_shape: ImageShape, channels: Sequence[int] = (16, 32), kernel: int = 4
    ) -> None:
        super().__init__()
        in_channels, height, width = image_shape
        if min(image_shape) < 1:
            raise ValueError(f"image_shape must be positive, got {image_shape!r}")
        if not channels or min(channels) < 1:
            raise ValueError(f"channels must be one or more positive widths, got {channels!r}")
        if kernel < 1:
            raise ValueError(f"kernel must be at least 1, got {kernel!r}")
        shrink = len(channels) * (kernel - 1)  # each stride-1 layer trims kernel - 1 pixels
        if min(height, width) - shrink < 1:
            raise ValueError(
                f"a {height}x{width} image is too small for {len(channels)} conv layers "
                f"of kernel {kernel}"
            )
        self.image_shape = image_shape
        self.convs = nn.ModuleList()
        self._layers: list[_ConvLayer] = []
        for i, out_channels in enumerate(channels):
            self.convs.append(nn.Conv2d(in_channels, out_channels, kernel, stride=1))
            out_h, out_w = height - kernel + 1, width - kernel + 1
            growth = (out_h * out_w * kernel * kernel) / (height * width)
            as_matmul = i == 0 or growth <= _MAX_PATCH_GROWTH
            # The image arrives channel-major (B, C, H, W); im2col layers leave their output
            # channels-last (B, H, W, C), and so does a native layer once flattened.
            index = _patch_index(in_channels, height, width, kernel, channels_last=i > 0)
            self.register_buffer(f"_patch_index_{i}", index if as_matmul else None, False)
            self._layers.append(
                _ConvLayer(as_matmul, kernel, out_h, out_w, in_channels * kernel * kernel)
            )
            in_channels, height, width = out_channels, out_h, out_w
        with torch.no_grad():
            self.out_dim = int(self(torch.zeros(1, *image_shape)).shape[1])

    def forward(self, image: Tensor) -> Tensor:
        """The embedding of a batch of images ``(B, C, H, W)``: ``(B, out_dim)``."""
        n = image.shape[0]
        x = image.reshape(n, -1)  # flat: channel-major for the image, channels-last after
        for i, (conv, layer) in enumerate(zip(self.convs, self._layers, strict=True)):
            assert isinstance(conv, nn.Conv2d)
            if layer.as_matmul:
                index: Tensor = getattr(self, f"_patch_index_{i}")
                patches = x.index_select(1, index).view(-1, layer.patch_size)
                out = F.linear(patches, conv.weight.view(conv.out_channels, -1), conv.bias)
                x = out.relu_().view(n, -1)  # (B, H', W', C') flat: channels-last
            else:  # never the first layer: x is channels-last here
                # (B, H, W, C) seen as NCHW is the channels_last layout, which oneDNN takes as
                # it is, and gives back: permuted back to (B, H', W', C'), it needs no copy.
                in_h, in_w = layer.out_h + layer.kernel - 1, layer.out_w + layer.kernel - 1
                nchw = x.view(n, in_h, in_w, -1).permute(0, 3, 1, 2)
                x = conv(nchw).relu_().permute(0, 2, 3, 1).reshape(n, -1)
        return x

    def reference_forward(self, image: Tensor) -> Tensor:
        """The same embedding computed with ``F.conv2d`` layer by layer (for tests)."""
        x = image
        for conv in self.convs:
            assert isinstance(conv, nn.Conv2d)
            x = F.relu(F.conv2d(x, conv.weight, conv.bias))
        return x.permute(0, 2, 3, 1).flatten(1)


_MAX_PATCH_GROWTH = 4.0
"""Largest patch-matrix / input size ratio at which a layer after the first is done as im2col."""


@dataclass(frozen=True)
class _ConvLayer:
    """How one conv layer of an ``ImageEncoder`` is computed, and its output size."""

    as_matmul: bool
    kernel: int
    out_h: int
    out_w: int
    patch_size: int
    """Entries of one patch: in_channels * kernel * kernel."""


def _patch_index(
    channels: int, height: int, width: int, kernel: int, *, channels_last: bool
) -> Tensor:
    """Flat input positions of every ``kernel`` x ``kernel`` patch, patch by patch (row-major
    over output positions), each in the kernel's (channel, row, col) order, so the gathered
    matrix times ``weight.view(out_channels, -1).T`` is the convolution.

    ``channels_last`` says how the input is flattened: (row, col, channel) or (channel, row, col).
    """
    c, a, b = torch.meshgrid(
        torch.arange(channels), torch.arange(kernel), torch.arange(kernel), indexing="ij"
    )
    rows = torch.arange(height - kernel + 1)[:, None]
    cols = torch.arange(width - kernel + 1)[None, :]
    if channels_last:
        window = (a * width + b) * channels + c
        corner = (rows * width + cols) * channels
    else:
        window = (c * height + a) * width + b
        corner = rows * width + cols
    return (corner.reshape(-1, 1) + window.reshape(1, -1)).reshape(-1)


class QNetwork(nn.Module):
    """Q-values of an abstract state: ``[ImageEncoder(image); vector]`` -> MLP -> ``n_actions``.

    ``image_shape`` None leaves the encoder out (an option whose abstraction has no ``img:``
    literal); ``vector_dim`` 0 leaves the vector out (the image is all the option sees). The
    MLP has ReLU after each hidden layer and a linear head.
    """

    def __init__(
        self,
        image_shape: ImageShape | None,
        vector_dim: int,
        n_actions: int = 6,
        hidden: Sequence[int] = (256, 256),
        channels: Sequence[int] = (16, 32),
        kernel: int = 4,
    ) -> None:
        super().__init__()
        if vector_dim < 0:
            raise ValueError(f"vector_dim must be at least 0, got {vector_dim!r}")
        if n_actions < 1:
            raise ValueError(f"n_actions must be at least 1, got {n_actions!r}")
        if min(hidden, default=1) < 1:
            raise ValueError(f"hidden sizes must be positive, got {hidden!r}")
        self.encoder = (
            ImageEncoder(image_shape, channels, kernel) if image_shape is not None else None
        )
        self.image_shape = image_shape
        self.vector_dim = vector_dim
        self.n_actions = n_actions
        in_dim = vector_dim + (self.encoder.out_dim if self.encoder is not None else 0)
        if in_dim == 0:
            raise ValueError("a QNetwork needs an image, a vector, or both")
        layers: list[nn.Module] = []
        for width in hidden:
            # In place: a linear layer's backward needs its input, never its output.
            layers += [nn.Linear(in_dim, width), nn.ReLU(inplace=True)]
            in_dim = width
        layers.append(nn.Linear(in_dim, n_actions))
        self.mlp = nn.Sequential(*layers)

    def forward(self, image: Tensor | None, vector: Tensor) -> Tensor:
        """Q-values ``(B, n_actions)`` of images ``(B, C, H, W)`` (or None) and vectors
        ``(B, vector_dim)`` (``(B, 0)`` when the option selects no structured feature)."""
        if self.encoder is None:
            features = vector
        else:
            if image is None:
                raise ValueError("this QNetwork reads an image, got None")
            embedding = self.encoder(image)
            features = torch.cat((embedding, vector), dim=1) if self.vector_dim else embedding
        q: Tensor = self.mlp(features)
        return q
