"""Statistics-Based Mask (SBM), as RNW's released ``models/rnw.py`` (compute_disp_losses, get_static_mask).

Per source frame, d_ts = per-pixel mean over channels of |I_t - I_s| (B, 1, H, W), on the MCIE-enhanced frames
when MCIE is on. At every loss scale and for every source frame, the epsilon-th percentile of d_ts per image,
averaged over the batch, updates an EWMA (momentum beta = 0.98; the first observation initialises it); each
process of a distributed run keeps its own EWMA, as the released code does. Pixels with d_ts below the EWMA are
masked. With five scales and two sources that is ten updates per iteration, so the value of the previous
iteration keeps weight beta^10 = 0.817 (an effective per-iteration momentum of 0.817).
"""

from __future__ import annotations

import torch


def frame_difference(target: torch.Tensor, source: torch.Tensor) -> torch.Tensor:
    """(B, C, H, W) x 2 -> d_ts (B, 1, H, W): mean absolute difference over channels."""
    return (target - source).abs().mean(1, keepdim=True)


def batch_percentile(diff: torch.Tensor, epsilon: float) -> torch.Tensor:
    """d_ts (B, 1, H, W) -> scalar: mean over the batch of each image's epsilon-th percentile (0..100), in float32
    (float64 for a float64 d_ts: the double-precision step of tests/test_train_speed.py)."""
    d = diff.detach().flatten(1)
    q = torch.quantile(d if d.dtype == torch.float64 else d.float(), epsilon / 100.0, dim=1)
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

    def percentiles(self, diffs: list[torch.Tensor]) -> list[float]:
        """Per source frame's d_ts, the batch percentile that an update takes."""
        return [float(batch_percentile(d, self.epsilon)) for d in diffs]

    def observe(self, diffs: list[torch.Tensor], percentiles: list[float] | None = None) -> float:
        """One update per source frame's d_ts, in order (one scale of one iteration); returns the new value.
        ``percentiles``: those of ``diffs`` computed before (every scale of a step observes the same d_ts)."""
        for p in self.percentiles(diffs) if percentiles is None else percentiles:
            self.update(p)
        return float(self.value)

    def masks(self, diffs: list[torch.Tensor]) -> list[torch.Tensor]:
        """Per source, (B, 1, H, W) float mask: 1 where d_ts > the running threshold, 0 where removed."""
        thr = 0.0 if self.value is None else self.value
        return [(d > thr).to(d.dtype) for d in diffs]

    def state_dict(self) -> dict:
        return {"epsilon": self.epsilon, "beta": self.beta, "value": self.value}

    def load_state_dict(self, state: dict) -> None:
        self.epsilon, self.beta, self.value = float(state["epsilon"]), float(state["beta"]), state["value"]
