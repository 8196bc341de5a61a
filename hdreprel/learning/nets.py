"""The torch modules of a learner: the image pre-processor and the Q-network on top of it.

``ImageEncoder`` is the paper's input pre-processor (Table I: 2 conv layers, kernel 4, stride 1,
ReLU); it turns the small grayscale image into the latent embedding that stands for the
``img:`` literals. ``QNetwork`` joins that embedding with the option's selected part of the
object vector (the merge module's output) and maps it through an MLP to one Q-value per action.
The end-to-end DQN baseline is the same ``QNetwork`` fed the whole vector.

Besides ``forward`` (acting, evaluation; differentiable by autograd), a ``QNetwork`` has a
hand-written backward for training: ``forward_taped`` also returns the activations that the
backward needs, and ``gradients`` computes every parameter's gradient from them.
``DoubleDQN.update`` uses that pair, not autograd.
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

    Each layer is one matrix product (``_MatmulConv`` says how; ``reference_forward`` is the
    textbook ``F.conv2d`` version that tests compare against): on images this small a native
    convolution call costs far more in fixed overhead than in arithmetic (oneDNN: ~60 µs per
    call even for one image). The layers' band matrices are gathered from the weights by one
    ``index_select`` for all layers.
    """

    _band_index: Tensor
    _zero: Tensor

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
        self.plans = nn.ModuleList()
        self.layers: list[tuple[nn.Conv2d, _MatmulConv]] = []
        """Each layer's parameters and the plan that computes it, first layer first."""
        # The band matrices are gathered from [weight0; bias0; weight1; bias1; ...; 0].
        in_widths = (in_channels, *channels[:-1])
        zero = sum(o * (c * kernel**2 + 1) for c, o in zip(in_widths, channels, strict=True))
        offset = 0
        for i, out_channels in enumerate(channels):
            conv = nn.Conv2d(in_channels, out_channels, kernel, stride=1)
            plan = _MatmulConv(
                in_channels, height, width, out_channels, kernel, first=i == 0, entries=offset
            )
            self.convs.append(conv)
            self.plans.append(plan)
            self.layers.append((conv, plan))
            offset += conv.weight.numel() + out_channels
            in_channels, height, width = out_channels, height - kernel + 1, width - kernel + 1
        band_index = torch.cat([plan.band_index(zero) for _, plan in self.layers])
        self.register_buffer("_band_index", band_index, False)
        self._band_sizes = [plan.band_shape[0] * plan.band_shape[1] for _, plan in self.layers]
        self.register_buffer("_zero", torch.zeros(1), persistent=False)
        with torch.no_grad():
            self.out_dim = int(self(torch.zeros(1, *image_shape)).shape[1])

    def forward(self, image: Tensor) -> Tensor:
        """The embedding of a batch of images ``(B, C, H, W)``: ``(B, out_dim)``."""
        return self.forward_taped(image)[0]

    def forward_taped(
        self, image: Tensor, first_patches: Tensor | None = None
    ) -> tuple[Tensor, list[_ConvTape]]:
        """The embedding, and what each layer's backward needs. ``first_patches``, if given,
        is the first layer's patch matrix of ``image``, already made by another network's pass
        over the same images (the update's target pass reuses the online pass's)."""
        n = image.shape[0]
        x = image.contiguous()  # channel-major; each layer's output is channels-last
        tapes = []
        for i, ((_, plan), band) in enumerate(zip(self.layers, self._bands(), strict=True)):
            patches = first_patches if i == 0 and first_patches is not None else plan.patches(x, n)
            out = _linear(patches, band[:-1].t(), band[-1], relu=True)
            tapes.append(_ConvTape(patches, band, out))
            x = out
        return x.view(n, -1), tapes

    def _bands(self) -> list[Tensor]:
        """Each layer's band matrix (see ``_MatmulConv``), all gathered by one operation."""
        entries = []
        for conv, _ in self.layers:
            assert conv.bias is not None
            entries += [conv.weight.view(-1), conv.bias]
        gathered = torch.cat((*entries, self._zero)).index_select(0, self._band_index)
        parts = gathered.split_with_sizes(self._band_sizes)
        return [
            part.view(plan.band_shape) for part, (_, plan) in zip(parts, self.layers, strict=True)
        ]

    def reference_forward(self, image: Tensor) -> Tensor:
        """The same embedding computed with ``F.conv2d`` layer by layer (for tests)."""
        x = image
        for conv in self.convs:
            assert isinstance(conv, nn.Conv2d)
            x = F.relu(F.conv2d(x, conv.weight, conv.bias))
        return x.permute(0, 2, 3, 1).flatten(1)


class _MatmulConv(nn.Module):
    """How one stride-1 conv layer is computed as one matrix product (its weights are the
    ``nn.Conv2d`` beside it), and the index tensors that the product and its backward use.

    A row of the *patch matrix* holds the input under ``block`` adjacent pixels of one output
    row: ``kernel`` input rows of ``block + kernel - 1`` pixels, all channels. The *band
    matrix* maps it to those outputs: its entry for input (channel c, row r, column s) and
    output (column s', channel o) is ``weight[o, c, r, s - s']`` where ``0 <= s - s' <
    kernel``, else 0; an extra last row holds the bias. ``block`` is one of

    - 1, classic im2col: the band has no zeros, but the patch matrix is ``kernel**2`` times
      the input, copied in short runs, and the input's gradient is a scatter-add of it;
    - the output width, a *row band*: a patch is ``kernel`` whole input rows, contiguous in
      memory (the patch matrix is about ``kernel`` times the input, copied in long runs, and
      the input's gradient is added back row by row), but the band (a row-Toeplitz matrix)
      holds ``width / kernel`` times the nonzero weights, and the product does that much
      more arithmetic.

    A layer is a row band where ``width / kernel`` is at most ``_MAX_ROW_BAND_WASTE``; the
    first layer, whose input needs no gradient and whose im2col product has an inner dimension
    of only ``kernel**2`` with one image channel (slow for a matrix product), up to
    ``_MAX_FIRST_ROW_BAND_WASTE``: the thresholds at which whole updates got faster
    (docs/notes/update-speed.md#row-bands-in-the-convolutions).

    The first layer reads the image, channel-major ``(n, C, H, W)``, so its patch columns are
    in (channel, row, column) order; later layers read the previous output, channels-last
    ``(n, H, W, C)``: (row, column, channel). Either way the output is channels-last.
    """

    weight_grad_index: Tensor
    fold_index: Tensor | None

    def __init__(
        self,
        in_channels: int,
        in_height: int,
        in_width: int,
        out_channels: int,
        kernel: int,
        *,
        first: bool,
        entries: int,
    ) -> None:
        """``entries``: where this layer's weight, then bias, start in the vector that the
        encoder gathers band matrices from."""
        super().__init__()
        c, h, w, k, o = in_channels, in_height, in_width, kernel, out_channels
        out_h, out_w = h - k + 1, w - k + 1
        limit = _MAX_FIRST_ROW_BAND_WASTE if first else _MAX_ROW_BAND_WASTE
        block = out_w if w / k <= limit else 1
        span = block + k - 1  # input columns under a patch
        self.block = block
        self.out_channels = o
        self.rows_per_image = out_h * (out_w // block)
        self.patch_size = c * k * span
        self.band_shape = (self.patch_size + 1, block * o)
        # The patch matrix as a strided view of the input: (image, output row, block, then
        # the patch: channel, input row, input column for the first layer; else row, column,
        # channel).
        self.image_size = c * h * w
        if first:
            self.patch_shape = (out_h, out_w // block, c, k, span)
            self.patch_strides = (w, block, h * w, w, 1)
        else:
            self.patch_shape = (out_h, out_w // block, k, span, c)
            self.patch_strides = (w * c, block * c, w * c, c, 1)
        self._geometry = (first, c, k, o, span, entries)

        # weight_grad_index: for each output column in a block, then each weight (o, c, a, b),
        # the flat band entry it fills; a weight's gradient is the sum over the columns.
        at, wo, wc, wa, wb = index_grids(block, o, c, k, k)
        col = wb + at
        patch = (wc * k + wa) * span + col if first else (wa * span + col) * c + wc
        entry = (patch * (block * o) + at * o + wo).reshape(-1)
        self.register_buffer("weight_grad_index", entry, False)

        # fold_index: where each patch entry's gradient goes in the (channels-last) input, in
        # units of one pixel's channels, or of a whole input row for a row band (fewer,
        # longer slices: measured 1.5x faster). The first layer's input needs no gradient.
        self.in_shape = (h, w, c)
        self.fold_unit = w * c if block == out_w else c
        if block == out_w:
            out_row, row = index_grids(out_h, k)
            fold = out_row + row
        else:
            out_row, out_col, row, col = index_grids(out_h, out_w, k, k)
            fold = (out_row + row) * w + out_col + col
        self.register_buffer("fold_index", None if first else fold.reshape(-1), False)

    def band_index(self, zero: int) -> Tensor:
        """Where each entry of the flat band matrix comes from in the encoder's gathered
        vector: a weight, the bias (last row), or the entry ``zero``, which is 0."""
        first, c, k, o, span, entries = self._geometry
        # Each patch column's (channel, input row, input column), in the patch's order:
        if first:
            channel, row, col = index_grids(c, k, span)
        else:
            row, col, channel = index_grids(k, span, c)
        channel, row, col = (t.reshape(-1, 1) for t in (channel, row, col))
        out_col, out_channel = (t.reshape(1, -1) for t in index_grids(self.block, o))
        tap = col - out_col  # the kernel column joining input and output column
        weight = entries + ((out_channel * c + channel) * k + row) * k + tap.clamp(0, k - 1)
        index = torch.where((tap >= 0) & (tap < k), weight, zero)
        bias = entries + o * c * k * k + out_channel
        return torch.cat((index, bias)).reshape(-1)

    def patches(self, x: Tensor, n: int) -> Tensor:
        """The patch matrix ``(n * rows_per_image, patch_size)`` of ``n`` inputs laid out
        contiguously in ``x``."""
        view = x.as_strided((n, *self.patch_shape), (self.image_size, *self.patch_strides))
        return view.reshape(n * self.rows_per_image, self.patch_size)

    def weight_and_bias_grads(
        self, grad_out: Tensor, patches: Tensor, weight_grad: Tensor, bias_grad: Tensor
    ) -> None:
        """Write the gradients of the weight and the bias, given the output's ``grad_out``
        (``(rows, block * out_channels)``, already through the ReLU) and the patches."""
        grad_band = torch.mm(patches.t(), grad_out).view(-1)
        if self.block == 1:  # each weight fills one band entry
            torch.index_select(grad_band, 0, self.weight_grad_index, out=weight_grad.view(-1))
        else:
            per_entry = grad_band.index_select(0, self.weight_grad_index)
            torch.sum(per_entry.view(self.block, -1), 0, out=weight_grad.view(-1))
        torch.sum(grad_out.view(-1, self.out_channels), 0, out=bias_grad)

    def input_grad(self, grad_out: Tensor, band: Tensor, n: int) -> Tensor:
        """The gradient of the (channels-last, flat) input ``(n, H * W * C)``; not for the
        first layer."""
        assert self.fold_index is not None
        # the sum runs in float32 also in a bfloat16 update: index_add_ is 4x slower in bfloat16
        grad_patches = torch.mm(grad_out, band[:-1].t()).float()
        h, w, c = self.in_shape
        unit = self.fold_unit
        grad = grad_patches.new_zeros(n, h * w * c // unit, unit)
        grad.index_add_(1, self.fold_index, grad_patches.view(n, -1, unit))
        return grad.view(n, -1).to(grad_out.dtype)


_MAX_ROW_BAND_WASTE = 1.5
"""Largest width / kernel at which a layer after the first is a row band (``_MatmulConv``)."""

_MAX_FIRST_ROW_BAND_WASTE = 3.0
"""The same for the first layer."""


def index_grids(*sizes: int) -> list[Tensor]:
    """Index grids over ``sizes``, one per axis (``torch.meshgrid``, "ij")."""
    return list(torch.meshgrid(*(torch.arange(n) for n in sizes), indexing="ij"))


@dataclass(frozen=True, eq=False)
class _ConvTape:
    """What one conv layer's backward needs from its forward."""

    patches: Tensor
    band: Tensor
    out: Tensor
    """The output after the ReLU, ``(rows, block * out_channels)``."""


@dataclass(frozen=True, eq=False)
class Tape:
    """What ``QNetwork.gradients`` needs from a ``forward_taped`` pass: each layer's input and
    output, batch first, so that the backward of the first rows alone is a slice."""

    batch: int
    convs: list[_ConvTape]
    linear_inputs: list[Tensor]
    """The MLP's input (features) and each hidden layer's output after its ReLU."""

    def first_patches(self, start: int) -> Tensor | None:
        """The first conv layer's patch rows of images ``start:`` (None without images)."""
        if not self.convs:
            return None
        patches = self.convs[0].patches
        return patches[start * (patches.shape[0] // self.batch) :]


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
        n_actions: int,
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
        self.embedding_dim = self.encoder.out_dim if self.encoder is not None else 0
        in_dim = vector_dim + self.embedding_dim
        if in_dim == 0:
            raise ValueError("a QNetwork needs an image, a vector, or both")
        layers: list[nn.Module] = []
        for width in hidden:
            layers += [nn.Linear(in_dim, width), nn.ReLU(inplace=True)]
            in_dim = width
        layers.append(nn.Linear(in_dim, n_actions))
        self.mlp = nn.Sequential(*layers)
        self.linears = [m for m in self.mlp if isinstance(m, nn.Linear)]

    def forward(self, image: Tensor | None, vector: Tensor) -> Tensor:
        """Q-values ``(B, n_actions)`` of images ``(B, C, H, W)`` (or None) and vectors
        ``(B, vector_dim)`` (``(B, 0)`` when the option selects no structured feature)."""
        return self.forward_taped(image, vector)[0]

    def forward_taped(
        self, image: Tensor | None, vector: Tensor, first_patches: Tensor | None = None
    ) -> tuple[Tensor, Tape]:
        """The Q-values, and the ``Tape`` that ``gradients`` takes (``first_patches``: see
        ``ImageEncoder.forward_taped``)."""
        conv_tapes: list[_ConvTape] = []
        if self.encoder is None:
            features = vector
        else:
            if image is None:
                raise ValueError("this QNetwork reads an image, got None")
            embedding, conv_tapes = self.encoder.forward_taped(image, first_patches)
            features = torch.cat((embedding, vector), dim=1) if self.vector_dim else embedding
        inputs = []
        x = features
        for i, linear in enumerate(self.linears):
            # the dtype of each layer's weights (one of a bfloat16 update's is float32)
            x = x.to(linear.weight.dtype)
            inputs.append(x)
            # A linear layer's backward needs its input, never its output.
            x = _linear(x, linear.weight, linear.bias, relu=i + 1 < len(self.linears))
        return x, Tape(int(vector.shape[0]), conv_tapes, inputs)

    def gradients(self, tape: Tape, grad_q: Tensor, out: Sequence[Tensor]) -> None:
        """Backpropagate ``grad_q`` (``(rows, n_actions)``: d loss / d Q-values of the first
        ``rows`` of the taped batch) by hand, writing each parameter's gradient into ``out``
        (tensors shaped like ``parameters()``, in its order); call it with autograd off.

        The result is what autograd gives for ``(q[:rows] * grad_q).sum()``. It is computed
        from the first ``rows`` of each saved activation, so a forward pass over more rows
        (the update's ``[s; s']``) costs the backward nothing, and it skips what no parameter
        needs: the image's gradient (the first conv layer's input) and the vector part of the
        features' gradient. It exists for speed: networks this small are bound by per-operation
        overhead, and autograd's backward of the same forward pass makes a whole update slower
        (docs/notes/update-speed.md#the-hand-written-update-against-autograd).
        """
        rows = grad_q.shape[0]
        grads = iter(out)
        conv_grads = [(next(grads), next(grads)) for _ in tape.convs]
        linear_grads = [(next(grads), next(grads)) for _ in self.linears]
        grad = grad_q
        for i in range(len(self.linears) - 1, -1, -1):
            linear = self.linears[i]
            x = tape.linear_inputs[i][:rows]
            grad = grad.to(x.dtype)
            weight_grad, bias_grad = linear_grads[i]
            torch.mm(grad.t(), x, out=weight_grad)
            torch.sum(grad, 0, out=bias_grad)
            if i > 0:
                grad = _relu_backward(torch.mm(grad, linear.weight), x)
            elif tape.convs:
                grad = torch.mm(grad, linear.weight[:, : self.embedding_dim])
        if not tape.convs:
            return
        assert self.encoder is not None
        layers = self.encoder.layers
        for i in range(len(tape.convs) - 1, -1, -1):
            plan, conv_tape = layers[i][1], tape.convs[i]
            conv_rows = rows * plan.rows_per_image
            grad = _relu_backward(grad.view(conv_rows, -1), conv_tape.out[:conv_rows])
            plan.weight_and_bias_grads(grad, conv_tape.patches[:conv_rows], *conv_grads[i])
            if i > 0:
                grad = plan.input_grad(grad, conv_tape.band, rows)


def _linear(x: Tensor, weight: Tensor, bias: Tensor, *, relu: bool) -> Tensor:
    """``F.linear(x, weight, bias)``, then a ReLU in place if ``relu``.

    In bfloat16 it is one call of oneDNN's linear with the bias and the ReLU fused in, which
    gives the same values: torch's bfloat16 ``addmm`` first copies the bias into the output
    and then accumulates onto it; the fused call is faster in bfloat16 and no faster in float32
    (MKL), so it is used in bfloat16 only (docs/notes/update-speed.md#fused-bias-and-relu).
    """
    if x.dtype == torch.bfloat16 and _FUSED_LINEAR is not None:
        fused: Tensor = _FUSED_LINEAR(x, weight, bias, "relu" if relu else "none", [], "")
        return fused
    out = F.linear(x, weight, bias)
    return out.relu_() if relu else out


def _onednn_bfloat16() -> bool:
    """Whether oneDNN runs bfloat16 on this CPU (it needs AVX-512 or AMX: on an AVX2-only
    CPU its fused linear raises "could not create a primitive descriptor")."""
    probe = getattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", None)
    return probe is not None and bool(probe())


_FUSED_LINEAR = (
    torch.ops.mkldnn._linear_pointwise
    if torch.backends.mkldnn.is_available()  # type: ignore[no-untyped-call]
    and hasattr(torch.ops.mkldnn, "_linear_pointwise")
    and _onednn_bfloat16()
    else None
)
"""oneDNN's linear with a fused activation, where this torch build and CPU have it for
bfloat16; elsewhere a bfloat16 layer is torch's linear and ReLU (the same values, slower)."""


def _relu_backward(grad: Tensor, out: Tensor) -> Tensor:
    """``grad`` where the ReLU's output ``out`` is positive, else 0 (one fused op)."""
    result: Tensor = torch.ops.aten.threshold_backward(grad, out, 0)
    return result
