"""View synthesis as the released code: the sampling position of RNW's projection (normalised by W - 1, sampled
with align_corners=False), border padding at the image edge, and a true forward motion + true depth of the
analytic corridor reconstructing the target from the next frame far better than the unwarped frame."""

from __future__ import annotations

import numpy as np
import torch
from support.toy import render

from nightbench.models.pose_net import pose_matrix
from nightbench.models.warping import warp_source


def _K(w: int, h: int) -> np.ndarray:
    return np.array([[0.6 * w, 0, (w - 1) / 2], [0, 0.6 * w, (h - 1) / 2], [0, 0, 1]])


def _t(a: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(a)).float()


def _ramps(w: int, h: int) -> torch.Tensor:
    """(1, 2, h, w): channel 0 = x pixel index, channel 1 = y pixel index (bilinear sampling returns positions)."""
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64), indexing="ij")
    return torch.stack([xs, ys])[None]


def test_identity_pose_samples_where_the_released_projection_does():
    """Identity motion: pixel (x, y) is sampled at x W/(W-1) - 1/2, y H/(H-1) - 1/2, clamped to the image."""
    w, h = 16, 8
    K = torch.from_numpy(_K(w, h))[None]
    out = warp_source(_ramps(w, h), torch.full((1, 1, h, w), 5.0, dtype=torch.float64),
                      torch.eye(4, dtype=torch.float64)[None], K)
    x_expected = np.clip(np.arange(w) * w / (w - 1) - 0.5, 0, w - 1)
    y_expected = np.clip(np.arange(h) * h / (h - 1) - 0.5, 0, h - 1)
    np.testing.assert_allclose(out[0, 0].numpy(), np.broadcast_to(x_expected, (h, w)), atol=1e-9)
    np.testing.assert_allclose(out[0, 1].numpy(), np.broadcast_to(y_expected[:, None], (h, w)), atol=1e-9)


def test_points_leaving_the_source_take_the_border_pixel():
    """Every point moved 100 m sideways leaves the source image: border padding gives the edge column's value
    (zero padding would give 0)."""
    w, h = 16, 8
    src = _ramps(w, h) + 1.0
    T = torch.eye(4, dtype=torch.float64)
    T[0, 3] = 100.0  # target points land far right of the source image
    out = warp_source(src, torch.full((1, 1, h, w), 5.0, dtype=torch.float64), T[None],
                      torch.from_numpy(_K(w, h))[None])
    np.testing.assert_allclose(out[0, 0].numpy(), float(w), atol=1e-9)  # value of the last column (x = w - 1, +1)
    T[0, 3] = -100.0
    out = warp_source(src, torch.full((1, 1, h, w), 5.0, dtype=torch.float64), T[None],
                      torch.from_numpy(_K(w, h))[None])
    np.testing.assert_allclose(out[0, 0].numpy(), 1.0, atol=1e-9)  # first column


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
    # (the released projection's W/(W-1) stretch, test above, leaves a sub-pixel misalignment: 0.30x of the
    # unwarped error here, where sampling at the exact projected position would do better)
    assert err_warped < 0.4 * err_unwarped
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


def test_rotation_is_the_released_rodrigues_with_its_epsilon():
    """models/utils.py rot_from_axisangle: angle = |v|, axis = v / (angle + 1e-7), Rodrigues' formula. The 1e-7
    shrinks the axis of small rotations: at |v| = 1e-6 the rotation is 1/1.1 of the exact one (torch.matrix_exp
    of the skew matrix), which the formula below restates."""
    from nightbench.models.pose_net import rotation_from_axis_angle

    def skew(k: torch.Tensor) -> torch.Tensor:
        z = torch.zeros(())
        return torch.stack([torch.stack([z, -k[2], k[1]]), torch.stack([k[2], z, -k[0]]),
                            torch.stack([-k[1], k[0], z])])

    g = torch.Generator().manual_seed(1)
    vs = torch.cat([0.4 * torch.randn(3, 3, generator=g, dtype=torch.float64),
                    torch.tensor([[1e-6, 0, 0], [0, 0, 0]], dtype=torch.float64)])
    R = rotation_from_axis_angle(vs)
    for v, r in zip(vs, R):
        angle = v.norm()
        k = v / (angle + 1e-7)
        expected = torch.cos(angle) * torch.eye(3, dtype=torch.float64) + torch.sin(angle) * skew(k) + \
            (1 - torch.cos(angle)) * torch.outer(k, k)
        torch.testing.assert_close(r, expected, rtol=0, atol=1e-15)
    torch.testing.assert_close(R[:3], torch.linalg.matrix_exp(torch.stack([skew(v) for v in vs[:3]])), rtol=0,
                               atol=1e-6)
    assert abs(float(R[3, 2, 1]) - 1e-6 / 1.1) < 1e-15 and abs(float(R[3, 2, 1]) - 1e-6) > 9e-8
    assert torch.equal(R[4], torch.eye(3, dtype=torch.float64))
    T = pose_matrix(vs[:1], torch.tensor([[1.0, 2.0, 3.0]], dtype=torch.float64), invert=True)
    torch.testing.assert_close(T[0, :3, 3], -R[0].T @ torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64))
