"""Network helpers only the tests use."""

from __future__ import annotations

from torch import nn


def receptive_field(net: nn.Module) -> int:
    """Receptive field in input pixels of a chain of convolutions (kernel k, stride s): r += (k - 1) * jump."""
    r, jump = 1, 1
    for m in net.modules():
        if isinstance(m, nn.Conv2d):
            r += (m.kernel_size[0] - 1) * jump
            jump *= m.stride[0]
    return r
