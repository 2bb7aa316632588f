"""Statistics-Based Mask (SBM): remove pixels whose target/source difference is below a running threshold.

Per source frame, d_ts = per-pixel mean over channels of |I_t - I_s| (B, 1, H, W). The epsilon-th percentile of
d_ts per image, averaged over the batch (and the source frames, and the processes of a distributed run), updates
an EWMA (beta = 0.98; the first observation initialises it). Pixels with d_ts below the EWMA are masked.
"""

from __future__ import annotations

import torch


def frame_difference(target: torch.Tensor, source: torch.Tensor) -> torch.Tensor:
    """(B, C, H, W) x 2 -> d_ts (B, 1, H, W): mean absolute difference over channels."""
    return (target - source).abs().mean(1, keepdim=True)


def batch_percentile(diff: torch.Tensor, epsilon: float) -> torch.Tensor:
    """d_ts (B, 1, H, W) -> scalar: mean over the batch of each image's epsilon-th percentile (0..100)."""
    q = torch.quantile(diff.detach().flatten(1).float(), epsilon / 100.0, dim=1)
    return q.mean()


class StatisticsBasedMask:
    """EWMA of the batch percentile, and the mask [d_ts > EWMA] (1 = keep)."""

    def __init__(self, epsilon: float, beta: float = 0.98):
        self.epsilon = float(epsilon)
        self.beta = float(beta)
        self.value: float | None = None

    def update(self, statistic: float) -> float:
        """EWMA step: value = beta * value + (1 - beta) * statistic (value = statistic the first time)."""
        statistic = float(statistic)
        self.value = statistic if self.value is None else self.beta * self.value + (1 - self.beta) * statistic
        return self.value

    def statistic(self, diffs: list[torch.Tensor]) -> torch.Tensor:
        """Batch statistic of this step over all source frames' d_ts."""
        return torch.stack([batch_percentile(d, self.epsilon) for d in diffs]).mean()

    def masks(self, diffs: list[torch.Tensor]) -> list[torch.Tensor]:
        """Per source, (B, 1, H, W) float mask: 1 where d_ts > the running threshold, 0 where removed."""
        thr = 0.0 if self.value is None else self.value
        return [(d > thr).to(d.dtype) for d in diffs]

    def state_dict(self) -> dict:
        return {"epsilon": self.epsilon, "beta": self.beta, "value": self.value}

    def load_state_dict(self, state: dict) -> None:
        self.epsilon, self.beta, self.value = float(state["epsilon"]), float(state["beta"]), state["value"]
