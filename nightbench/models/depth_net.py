"""RNW's depth network (``models/disp_encoder.py``, ``models/disp_decoder.py`` of the released code): the
RNW-variant ResNet encoder and a decoder with 1x1 skip reductions and five sigmoid disparity heads.

Decoder, for encoder features f0..f4 (strides 2..32): ``reduce_i`` = 1x1 convolutions without bias to 64, 64, 128,
256, 512 channels; ``conv_i`` = 3x3 reflect-padded convolutions with bias (512->512, 512->256, 256->128, 128->64,
64->64 for i = 4..0); ``up_i`` = nearest x2 upsampling, a 3x3 reflect-padded convolution (512->512, 512->256,
256->128, 128->64, 128->64) and LeakyReLU(0.01).
x4 = up4(lrelu(conv4(reduce4(f4)))); for i = 3..0: x_i = up_i(lrelu(cat(conv_i(x_{i+1}), reduce_i(f_i)))).
Scale s's disparity = sigmoid(3x3 reflect-padded conv(x_s)) at 1/2^s of the input (x0 full .. x4 1/16).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from nightbench.models.resnet import LEAKY_SLOPE, ResNetEncoder

MIN_DEPTH = 0.1
MAX_DEPTH = 100.0
IMAGENET_MEAN, IMAGENET_STD = 0.45, 0.225
ALL_SCALES = (0, 1, 2, 3, 4)
REDUCED = (64, 64, 128, 256, 512)  # channels of reduce_0 .. reduce_4


def disp_to_depth(disp: torch.Tensor, min_depth: float = MIN_DEPTH, max_depth: float = MAX_DEPTH) -> torch.Tensor:
    """Sigmoid output in [0, 1] -> depth in metres: 1 / (1/max + (1/min - 1/max) * disp)."""
    min_disp, max_disp = 1.0 / max_depth, 1.0 / min_depth
    return 1.0 / (min_disp + (max_disp - min_disp) * disp)


def reorder_channels(x: torch.Tensor, order: str) -> torch.Tensor:
    """RGB frames (B, 3k, H, W) -> the channel order the network was trained on: 'rgb' keeps them, 'bgr' reverses
    each frame's three channels (the released code feeds OpenCV's BGR images, ``cv2.imread``, to its networks)."""
    if order == "rgb":
        return x
    if order != "bgr":
        raise ValueError(f"unknown input_order '{order}' (rgb or bgr)")
    b, c, h, w = x.shape
    return x.view(b, c // 3, 3, h, w).flip(2).reshape(b, c, h, w)


def _conv3x3(cin: int, cout: int) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, 3, padding=1, padding_mode="reflect", bias=True)


# Which of a 3x3 kernel's rows (columns) act on each tap of the equivalent stride-2 transposed convolution: on a
# nearest-upsampled map, output row 2i reads input rows (i-1, i, i) and row 2i+1 rows (i, i, i+1), so taps 3, 1
# (output row 2i) and 2, 0 (row 2i+1) of a 4-tap kernel carry w0, w1+w2 and w0+w1, w2.
_TAPS = ((0.0, 0.0, 1.0), (0.0, 1.0, 1.0), (1.0, 1.0, 0.0), (1.0, 0.0, 0.0))
# The same sums per output phase: output row 2i + a reads the edge-padded input's rows i + a, i + a + 1 (padded
# coordinates) with the 3x3 rows (w0, w1 + w2) for a = 0 and (w0 + w1, w2) for a = 1; indexed (a, tap, 3x3 row).
_PHASE_TAPS = (((1.0, 0.0, 0.0), (0.0, 1.0, 1.0)), ((1.0, 1.0, 0.0), (0.0, 0.0, 1.0)))
SUBPIXEL_MIN_PIXELS = 512  # below this input area (10x18 at the rc recipe's 1/32) the plain path is faster on CPU
PHASE_MIN_PIXELS = 32768  # from this input area (160x288 at rc's 1/2) the four-phase convolution is faster on CPU
# Disparity heads take the tap-sum form from this map area: at 288x160 and 576x320 (the rc recipe's two largest
# heads) it takes 12 and 48 ms forward and backward against the direct convolution's 37 and 146 ms (one core); at
# 144x80 both take 18 ms. That also keeps a 64x64 step bit for bit as before: there (random networks, nearly
# constant maps) the discriminator's float32 gradients are ill-conditioned (3.6e-3 relative L2 from float64, with
# either head form), and with the tap-sum form the rounding by which tests/test_train_release_step.py's restated
# release differs moves them and the decoder's by up to 6e-4 (with the direct form 6e-6; that test allows 1e-4)
TAP_SUM_MIN_PIXELS = 16384


def _phase_view(z: torch.Tensor) -> torch.Tensor:
    """(B, 4C, H + 1, W + 1) phase maps, channel 4c + 2a + b holding output pixels (2i + a, 2j + b) at (i + a, j + b)
    -> a (B, C, H, 2, W, 2) view of them, element (c, i, a, j, b) = z[4c + 2a + b, i + a, j + b]."""
    b, _, h1, w1 = z.shape
    sb, sc, sh, sw = z.stride()
    return z.as_strided((b, z.shape[1] // 4, h1 - 1, 2, w1 - 1, 2),
                        (sb, 4 * sc, sh, 2 * sc + sh, sw, sc + sw), z.storage_offset())


class _Interleave(torch.autograd.Function):
    """(B, 4C, H + 1, W + 1) phase maps -> (B, C, 2H, 2W): each output pixel copied from its phase's map
    (one gather pass); backward scatters the gradient back into zeroed phase maps (one pass, no overlap)."""

    @staticmethod
    def forward(ctx, z: torch.Tensor) -> torch.Tensor:
        ctx.shape = z.shape
        b, c4, h1, w1 = z.shape
        return _phase_view(z).reshape(b, c4 // 4, 2 * (h1 - 1), 2 * (w1 - 1))

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        gz = grad.new_zeros(ctx.shape)
        view = _phase_view(gz)
        view.copy_(grad.reshape(view.shape))
        return gz


class UpConv(nn.Module):
    """Nearest x2 upsampling, 3x3 reflect-padded convolution, LeakyReLU(0.01): (B, cin, H, W) -> (B, cout, 2H, 2W).

    With ``subpixel`` (the default) the same function is computed without making the upsampled map: each output
    pixel (2i + a, 2j + b) is a 2x2 convolution of the input padded by edge replication (the upsampled map's
    reflected border is the input's edge pixel) whose weights sum the 3x3 weights that fall on one input pixel.
    That is 4 instead of 9 multiply-adds per output pixel and channel, forward and backward. Computed as a
    stride-2 transposed convolution with a 4x4 kernel, or, from ``PHASE_MIN_PIXELS`` input pixels, as one 2x2
    convolution to 4 cout phase channels interleaved by one copy (oneDNN's transposed convolution hands its
    result back through a reorder copy, 70-100 ms there on one core, the interleave 10 ms). Parameters and their
    names are unchanged, and results differ only by float rounding (closer to a float64 evaluation than the plain
    path, tests/test_train_speed.py)."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.conv = _conv3x3(cin, cout)
        self.act = nn.LeakyReLU(LEAKY_SLOPE, inplace=True)
        self.subpixel = True

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        pixels = x.shape[-1] * x.shape[-2]
        if not self.subpixel or pixels < SUBPIXEL_MIN_PIXELS:
            return self.act(self.conv(F.interpolate(x, scale_factor=2.0, mode="nearest")))
        w, bias = self.conv.weight, self.conv.bias
        xp = F.pad(x, (1, 1, 1, 1), mode="replicate")
        if pixels >= PHASE_MIN_PIXELS:
            taps = torch.tensor(_PHASE_TAPS, dtype=w.dtype, device=w.device)
            kernel = torch.einsum("atp,oipq,buq->oabitu", taps, w, taps).reshape(4 * w.shape[0], w.shape[1], 2, 2)
            return self.act(_Interleave.apply(F.conv2d(xp, kernel, bias.repeat_interleave(4))))
        taps = torch.tensor(_TAPS, dtype=w.dtype, device=w.device)
        kernel = torch.einsum("kp,oipq,lq->iokl", taps, w, taps)  # (cin, cout, 4, 4)
        return self.act(F.conv_transpose2d(xp, kernel, bias, stride=2, padding=3))


class _TapSum(torch.autograd.Function):
    """(B, 9C, H + 2, W + 2) per-tap maps, channels 9 groups of C in row-major tap order -> (B, C, H, W): output
    (i, j) = sum over taps (p, q) of map (p, q) at (i + p, j + q), added tap by tap in that order. Backward copies
    the gradient into each tap's window of zeroed maps (the windows lie in different channels: no overlap)."""

    @staticmethod
    def forward(ctx, z: torch.Tensor) -> torch.Tensor:
        ctx.shape = z.shape
        c, h, w = z.shape[1] // 9, z.shape[-2] - 2, z.shape[-1] - 2
        s = z[:, 0:c, 0:h, 0:w] + z[:, c:2 * c, 0:h, 1:w + 1]
        for t in range(2, 9):
            p, q = divmod(t, 3)
            s += z[:, t * c:(t + 1) * c, p:p + h, q:q + w]
        return s

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        gz = grad.new_zeros(ctx.shape)
        c, (h, w) = grad.shape[1], grad.shape[-2:]
        for t in range(9):
            p, q = divmod(t, 3)
            gz[:, t * c:(t + 1) * c, p:p + h, q:q + w] = grad
        return gz


class DispHead(nn.Conv2d):
    """A disparity head's 3x3 reflect-padded convolution (cin -> 1, with bias; the parameters of an nn.Conv2d):
    (B, cin, H, W) -> (B, 1, H, W), before the sigmoid.

    With ``tap_sum`` (the default) and from ``TAP_SUM_MIN_PIXELS`` pixels the same function is computed as a 1x1
    convolution to one map per tap (9 channels, an einsum), their reflect padding and the sum of the nine shifted
    maps: oneDNN's direct convolution to a single output channel runs at a fraction of its speed (at the rc
    recipe's full resolution, one core: 55 ms forward and 92 ms backward, the tap-sum form 15 and 34 ms), and the
    padding copies 9 channels instead of cin. Results differ by float rounding only (closer to a float64
    evaluation than the direct convolution, tests/test_train_speed.py)."""

    def __init__(self, cin: int):
        super().__init__(cin, 1, 3, padding=1, padding_mode="reflect", bias=True)
        self.tap_sum = True

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.tap_sum or x.shape[-1] * x.shape[-2] < TAP_SUM_MIN_PIXELS:
            return super().forward(x)
        w = self.weight  # (cout, cin, 3, 3) -> (9 cout, cin), tap-major
        taps = torch.einsum("tc,bchw->bthw", w.permute(2, 3, 0, 1).reshape(9 * w.shape[0], w.shape[1]), x)
        return _TapSum.apply(F.pad(taps, (1, 1, 1, 1), mode="reflect")) + self.bias.view(1, -1, 1, 1)


def set_subpixel(net: nn.Module, on: bool) -> None:
    """Switch every rounding-level reformulation in ``net`` on or off: each :class:`UpConv`'s sub-pixel path (off:
    upsample-then-convolve) and each :class:`DispHead`'s tap-sum form (off: the direct convolution)."""
    for m in net.modules():
        if isinstance(m, UpConv):
            m.subpixel = bool(on)
        elif isinstance(m, DispHead):
            m.tap_sum = bool(on)


class DepthDecoder(nn.Module):
    """Encoder features [f0..f4] -> {scale: disparity (B, 1, H/2^s, W/2^s)} for the requested scales."""

    def __init__(self, num_ch_enc: list[int], scales: tuple[int, ...] = ALL_SCALES):
        super().__init__()
        self.scales = tuple(sorted(scales))
        self.reduce = nn.ModuleList(nn.Conv2d(c, r, 1, bias=False) for c, r in zip(num_ch_enc, REDUCED))
        conv_io = [(64, 64), (128, 64), (256, 128), (512, 256), (512, 512)]  # conv_0 .. conv_4
        up_io = [(128, 64), (128, 64), (256, 128), (512, 256), (512, 512)]  # up_0 .. up_4
        self.conv = nn.ModuleList(_conv3x3(i, o) for i, o in conv_io)
        self.up = nn.ModuleList(UpConv(i, o) for i, o in up_io)
        self.act = nn.LeakyReLU(LEAKY_SLOPE)
        self.heads = nn.ModuleDict({str(s): DispHead(up_io[s][1]) for s in self.scales})

    def forward(self, features: list[torch.Tensor]) -> dict[int, torch.Tensor]:
        x = self.up[4](self.act(self.conv[4](self.reduce[4](features[4]))))
        xs = {4: x}
        for i in range(3, -1, -1):
            x = self.up[i](self.act(torch.cat([self.conv[i](x), self.reduce[i](features[i])], 1)))
            xs[i] = x
        return {s: torch.sigmoid(self.heads[str(s)](xs[s])) for s in self.scales}


class DepthNet(nn.Module):
    """Image (B, 3, H, W) RGB in [0, 1], H and W multiples of 32 -> {scale: disparity (B, 1, H/2^s, W/2^s)}.

    The image is reordered to ``input_order`` and normalised as (x - 0.45) / 0.225 inside, so callers always pass
    RGB."""

    def __init__(self, num_layers: int = 50, min_depth: float = MIN_DEPTH, max_depth: float = MAX_DEPTH,
                 scales: tuple[int, ...] = ALL_SCALES, input_order: str = "rgb"):
        super().__init__()
        if 0 not in scales or not set(scales) <= set(ALL_SCALES):
            raise ValueError(f"depth net scales must include 0 and lie in {list(ALL_SCALES)}, got {list(scales)}")
        reorder_channels(torch.zeros(1, 3, 1, 1), input_order)  # validates the order
        self.encoder = ResNetEncoder(num_layers, 3, pool=False, leaky=True)
        self.decoder = DepthDecoder(self.encoder.num_ch_enc, tuple(scales))
        self.min_depth, self.max_depth = float(min_depth), float(max_depth)
        self.input_order = input_order

    def forward(self, image: torch.Tensor) -> dict[int, torch.Tensor]:
        x = (reorder_channels(image, self.input_order) - IMAGENET_MEAN) / IMAGENET_STD
        return self.decoder(self.encoder(x))

    def depth(self, disp: torch.Tensor) -> torch.Tensor:
        return disp_to_depth(disp, self.min_depth, self.max_depth)
