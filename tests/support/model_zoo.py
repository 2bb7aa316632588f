"""Tiny depth models written from random weights in their published layouts, for the tests of the model sources
(``hf:`` and ``monodepth2:``): no download, a few thousand parameters each."""

from __future__ import annotations

import math

import torch

MH, MW = 64, 128  # the monodepth2 model's stored size (the smallest its decoder runs at: 2 x 4 at stride 32)


def tiny_depth_anything(folder, kind: str = "relative"):
    """A 2-layer Dinov2 Depth Anything (patch 14) and its DPT image processor (28 x 56 input), saved to ``folder``."""
    from transformers import DepthAnythingConfig, DepthAnythingForDepthEstimation, Dinov2Config, DPTImageProcessor

    torch.manual_seed(0)
    backbone = Dinov2Config(hidden_size=16, num_hidden_layers=2, num_attention_heads=2, intermediate_size=32,
                            patch_size=14, image_size=28, out_features=["stage1", "stage2"],
                            reshape_hidden_states=False)
    config = DepthAnythingConfig(backbone_config=backbone, reassemble_hidden_size=16, patch_size=14,
                                 neck_hidden_sizes=[8, 16], reassemble_factors=[2, 1], fusion_hidden_size=16,
                                 head_hidden_size=8, depth_estimation_type=kind, max_depth=80.0)
    DepthAnythingForDepthEstimation(config).eval().save_pretrained(folder, safe_serialization=True)
    DPTImageProcessor(size={"height": 28, "width": 56}, keep_aspect_ratio=False,
                      ensure_multiple_of=14).save_pretrained(folder)
    return folder


def tiny_dpt(folder):
    """A 2-layer DPT (its own ViT, square 32 x 32 input): its config does not say depth or disparity."""
    from transformers import DPTConfig, DPTForDepthEstimation, DPTImageProcessor

    torch.manual_seed(1)
    config = DPTConfig(hidden_size=16, num_hidden_layers=2, num_attention_heads=2, intermediate_size=32,
                       image_size=32, patch_size=8, backbone_out_indices=[0, 1], neck_hidden_sizes=[8, 16],
                       reassemble_factors=[2, 1], fusion_hidden_size=16, head_in_index=-1)
    DPTForDepthEstimation(config).eval().save_pretrained(folder, safe_serialization=True)
    DPTImageProcessor(size={"height": 32, "width": 32}, keep_aspect_ratio=False).save_pretrained(folder)
    return folder


def _bn(name: str, c: int) -> dict:
    return {f"{name}.weight": (c,), f"{name}.bias": (c,), f"{name}.running_mean": (c,), f"{name}.running_var": (c,),
            f"{name}.num_batches_tracked": ()}


def encoder_shapes(layers: int) -> dict:
    """torchvision ResNet-18/50 state_dict shapes by name (classifier included, as torchvision's model has it)."""
    counts, bottleneck = {18: ((2, 2, 2, 2), False), 50: ((3, 4, 6, 3), True)}[layers]
    shapes, cin = {"conv1.weight": (64, 3, 7, 7), **_bn("bn1", 64)}, 64
    for li, (planes, n) in enumerate(zip((64, 128, 256, 512), counts), 1):
        for b in range(n):
            p, out = f"layer{li}.{b}.", planes * (4 if bottleneck else 1)
            if bottleneck:
                shapes.update({p + "conv1.weight": (planes, cin, 1, 1), **_bn(p + "bn1", planes),
                               p + "conv2.weight": (planes, planes, 3, 3), **_bn(p + "bn2", planes),
                               p + "conv3.weight": (out, planes, 1, 1), **_bn(p + "bn3", out)})
            else:
                shapes.update({p + "conv1.weight": (planes, cin, 3, 3), **_bn(p + "bn1", planes),
                               p + "conv2.weight": (planes, planes, 3, 3), **_bn(p + "bn2", planes)})
            if b == 0 and (li > 1 or cin != out):
                shapes.update({p + "downsample.0.weight": (out, cin, 1, 1), **_bn(p + "downsample.1", out)})
            cin = out
    return {**shapes, "fc.weight": (1000, cin), "fc.bias": (1000,)}


def decoder_shapes(num_ch_enc: list[int], n_scales: int = 4) -> dict:
    """DepthDecoder's convs in OrderedDict order: ("upconv", i, 0), ("upconv", i, 1) for i = 4..0, ("dispconv", s)."""
    dec, shapes, k = (16, 32, 64, 128, 256), {}, 0
    for i in range(4, -1, -1):
        for cin in (num_ch_enc[-1] if i == 4 else dec[i + 1], dec[i] + (num_ch_enc[i - 1] if i else 0)):
            shapes.update({f"decoder.{k}.conv.conv.weight": (dec[i], cin, 3, 3), f"decoder.{k}.conv.conv.bias":
                           (dec[i],)})
            k += 1
    for s in range(n_scales):
        shapes.update({f"decoder.{k + s}.conv.weight": (1, dec[s], 3, 3), f"decoder.{k + s}.conv.bias": (1,)})
    return shapes


def random_state(shapes: dict, seed: int) -> dict:
    g = torch.Generator().manual_seed(seed)
    state = {}
    for name, shape in shapes.items():
        if name.endswith("num_batches_tracked"):
            state[name] = torch.tensor(7)
        elif name.endswith("running_var"):
            state[name] = 0.5 + torch.rand(shape, generator=g)
        elif name.endswith("weight") and len(shape) > 1:
            state[name] = torch.randn(shape, generator=g) * math.sqrt(1.0 / math.prod(shape[1:]))
        else:
            state[name] = 0.1 * torch.randn(shape, generator=g) + (1.0 if name.endswith("weight") else 0.0)
    return state


def write_monodepth2(folder, layers: int = 18, height: int = MH, width: int = MW, seed: int = 0):
    """encoder.pth and depth.pth as monodepth2's trainer saves them, from random tensors."""
    folder.mkdir(parents=True)
    enc = {f"encoder.{k}": v for k, v in random_state(encoder_shapes(layers), seed).items()}
    torch.save({**enc, "height": height, "width": width, "use_stereo": False}, folder / "encoder.pth")
    ch = [64, 64, 128, 256, 512] if layers < 50 else [64, 256, 512, 1024, 2048]
    torch.save(random_state(decoder_shapes(ch), seed + 1), folder / "depth.pth")
    return folder
