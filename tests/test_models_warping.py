"""View synthesis: identity pose + depth reproduces the target; a true forward motion + true depth of the
analytic corridor reconstructs the target from the next frame far better than the unwarped frame."""

from __future__ import annotations

import numpy as np
import torch

from nightbench.models.pose_net import pose_matrix
from nightbench.models.warping import warp_source
from nightbench.train.toy import render


def _K(w: int, h: int) -> np.ndarray:
    return np.array([[0.6 * w, 0, (w - 1) / 2], [0, 0.6 * w, (h - 1) / 2], [0, 0, 1]])


def _t(a: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(a)).float()


def test_identity_pose_reproduces_target():
    w, h = 64, 32
    img, depth = render(2.0, 0.0, _K(w, h), w, h)
    src = _t(img).permute(2, 0, 1)[None]
    out = warp_source(src, _t(depth)[None, None], torch.eye(4)[None], _t(_K(w, h))[None])
    torch.testing.assert_close(out, src, atol=1e-5, rtol=0)


def test_true_pose_and_depth_reconstruct_target():
    w, h = 128, 64
    K = _K(w, h)
    tgt, depth = render(2.0, 0.0, K, w, h)
    nxt, _ = render(2.5, 0.1, K, w, h)  # source camera 0.5 m forward, 0.1 m right
    # target-camera points into the source camera: X_s = X_t - (0.1, 0, 0.5)
    T_source_target = torch.eye(4)
    T_source_target[:3, 3] = torch.tensor([-0.1, 0.0, -0.5])
    out = warp_source(_t(nxt).permute(2, 0, 1)[None], _t(depth)[None, None], T_source_target[None], _t(K)[None])
    rec = out[0].permute(1, 2, 0).numpy()
    inner = (slice(8, -8), slice(16, -16))  # pixels that stay inside the source view
    err_warped = np.abs(rec - tgt)[inner].mean()
    err_unwarped = np.abs(nxt - tgt)[inner].mean()
    assert err_warped < 0.3 * err_unwarped
    # the wrong direction of motion does not reconstruct it
    T_wrong = T_source_target.clone()
    T_wrong[:3, 3] *= -1
    bad = warp_source(_t(nxt).permute(2, 0, 1)[None], _t(depth)[None, None], T_wrong[None], _t(K)[None])
    assert np.abs(bad[0].permute(1, 2, 0).numpy() - tgt)[inner].mean() > 3 * err_warped


def test_pose_matrix_inverse_and_rotation():
    g = torch.Generator().manual_seed(0)
    aa, t = 0.3 * torch.randn(4, 3, generator=g), torch.randn(4, 3, generator=g)
    T, T_inv = pose_matrix(aa, t), pose_matrix(aa, t, invert=True)
    torch.testing.assert_close(T_inv @ T, torch.eye(4).expand(4, 4, 4), atol=1e-5, rtol=0)
    # a rotation of pi/2 about z maps x to y
    Rz = pose_matrix(torch.tensor([[0, 0, np.pi / 2]]).float(), torch.zeros(1, 3))
    torch.testing.assert_close(Rz[0, :3, :3] @ torch.tensor([1.0, 0, 0]), torch.tensor([0.0, 1, 0]), atol=1e-6,
                               rtol=0)
