"""The training step's speed changes (docs/baseline.md "Training speed") compute what the step computed before them.

- Bit for bit: the target's SSIM statistics and the SBM percentiles once per step, SSIM's mean filters as shifted
  slices, L_G's backward without the discriminator's weight gradients, the daytime frames loaded ahead on a
  thread, glibc keeping freed memory: two full RNW steps (PBR + MCIE + SBM) with ``reference_step: false``, the
  depth network's rounding-level forms (``set_subpixel``) switched off and the discriminator's forward not reused
  give the same losses, gradients, weights and BatchNorm buffers as ``reference_step: true``, exactly.
- The discriminator step taking the scores of the step's own pooled maps from L_G's forward: from the same state,
  the same pool draws, the generator's gradients bit for bit and the discriminator's to batch-shape rounding.
- To float rounding: the sub-pixel up-convolution (4 instead of 9 multiply-adds per output; a transposed
  convolution, or four phases of one 2x2 convolution on large maps) and the disparity heads' tap-sum form are the
  same functions as upsample-then-convolve and the direct convolution; in float32 their outputs and gradients are
  no farther from a float64 evaluation than the plain path's. One full step with every change on, each pixel's
  minimum-reprojection winner pinned to the reference step's, is the reference step's function: in float64 the
  losses and gradients agree to 1e-6 relative (to ~1e-14 in fact); in float32 the losses to 1e-6 relative and each
  network's gradient to 1e-5 relative L2 (a pixel whose terms tie to rounding can change winner: one such pixel
  of 8192 moves the depth gradient by ~1e-4; at the rc input the unpinned difference is ~5e-4, less than the 6e-3
  by which the reference step itself differs between one and two threads).
"""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from support.rnw_toy import SMALL, write_rnw_toy

from nightbench.datasets.dataset import open_dataset
from nightbench.models import depth_net
from nightbench.models.depth_net import DispHead, UpConv, set_subpixel
from nightbench.models.losses import SSIMTarget, mean_filter3, min_reprojection, ssim_distance
from nightbench.train import distributed as dist_
from nightbench.train import loop as loop_module
from nightbench.train.data import collate
from nightbench.train.loop import Trainer
from nightbench.train.memory import keep_freed_memory
from nightbench.train.recipes import resolve

pytestmark = pytest.mark.usefixtures("one_torch_thread")

OUTPUT_NAMES = ("output", "d/dx", "d/dweight", "d/dbias")


def _same_function(plain64: list[torch.Tensor], fast64: list[torch.Tensor], plain: list[torch.Tensor],
                   fast: list[torch.Tensor]) -> None:
    """A reformulation's (output, d/dx, d/dweight, d/dbias) against the plain form's: equal to float64 rounding in
    float64 (the same function), and in float32 no farther from the float64 evaluation than twice the plain form's
    error (+1e-7)."""
    for a, b in zip(plain64, fast64):
        torch.testing.assert_close(b, a, rtol=1e-10, atol=1e-10)
    for name, p, f, t in zip(OUTPUT_NAMES, plain, fast, plain64):
        err_plain = float((p.double() - t).norm() / t.norm())
        err_fast = float((f.double() - t).norm() / t.norm())
        assert err_fast <= 2 * err_plain + 1e-7, (name, err_fast, err_plain)


def _upconv_outputs(m: UpConv, x: torch.Tensor, g: torch.Tensor, subpixel: bool) -> list[torch.Tensor]:
    """(output, d/dx, d/dweight, d/dbias) of ``m`` at ``x`` for the output gradient ``g``."""
    m.subpixel = subpixel
    x = x.detach().requires_grad_()
    y = m(x)
    return [y.detach(), *torch.autograd.grad(y, [x, m.conv.weight, m.conv.bias], g)]


@pytest.mark.parametrize("phase", [False, True], ids=["transposed", "phases"])
@pytest.mark.parametrize("cin,cout,h,w", [(8, 4, 24, 33), (16, 8, 37, 20), (32, 16, 40, 72)])
def test_subpixel_upconv_is_upsample_then_convolve(cin, cout, h, w, phase, monkeypatch):
    """Both sub-pixel forms (the transposed convolution; the four-phase convolution, taken from PHASE_MIN_PIXELS
    input pixels, here forced) against upsample-then-convolve in float64 and float32."""
    monkeypatch.setattr(depth_net, "PHASE_MIN_PIXELS", 0 if phase else 10 ** 9)
    torch.manual_seed(cin + h)
    m = UpConv(cin, cout)
    x, g = torch.randn(1, cin, h, w), torch.randn(1, cout, 2 * h, 2 * w)
    m64 = UpConv(cin, cout).double()
    m64.load_state_dict(m.state_dict())
    truth = _upconv_outputs(m64, x.double(), g.double(), subpixel=False)
    plain, sub = _upconv_outputs(m, x, g, subpixel=False), _upconv_outputs(m, x, g, subpixel=True)
    _same_function(truth, _upconv_outputs(m64, x.double(), g.double(), subpixel=True), plain, sub)
    for name, p, s in zip(OUTPUT_NAMES, plain, sub):
        assert float((s - p).norm() / p.norm()) < 1e-5, name


@pytest.mark.parametrize("cin,h,w", [(64, 40, 56), (128, 21, 30), (8, 2, 3)])
def test_tap_sum_head_is_the_direct_convolution(cin, h, w, monkeypatch):
    """A disparity head as a 1x1 convolution to per-tap maps and their shifted sum (taken from TAP_SUM_MIN_PIXELS,
    here forced): the 3x3 reflect-padded convolution's function (equal in float64), in float32 no farther from
    float64 than the direct convolution."""
    monkeypatch.setattr(depth_net, "TAP_SUM_MIN_PIXELS", 0)
    torch.manual_seed(cin + h)
    m = DispHead(cin)
    x, g = torch.randn(2, cin, h, w), torch.randn(2, 1, h, w)

    def outputs(net: DispHead, x: torch.Tensor, g: torch.Tensor, tap_sum: bool) -> list[torch.Tensor]:
        net.tap_sum = tap_sum
        x = x.detach().requires_grad_()
        y = net(x)
        return [y.detach(), *torch.autograd.grad(y, [x, net.weight, net.bias], g)]

    m64 = DispHead(cin).double()
    m64.load_state_dict(m.state_dict())
    _same_function(outputs(m64, x.double(), g.double(), tap_sum=False),
                   outputs(m64, x.double(), g.double(), tap_sum=True),
                   outputs(m, x, g, tap_sum=False), outputs(m, x, g, tap_sum=True))


def test_tap_sum_head_skips_small_maps():
    m = DispHead(4)
    x = torch.randn(1, 4, 64, 64)  # 4096 pixels: below TAP_SUM_MIN_PIXELS, the direct convolution either way
    a = m(x)
    m.tap_sum = False
    assert torch.equal(a, m(x))


def test_set_subpixel_switches_heads_and_upconvs():
    net = depth_net.DepthNet(18)
    set_subpixel(net, False)
    assert not any(m.subpixel for m in net.modules() if isinstance(m, UpConv))
    assert not any(m.tap_sum for m in net.modules() if isinstance(m, DispHead))
    set_subpixel(net, True)
    assert all(m.tap_sum for m in net.modules() if isinstance(m, DispHead))


def test_subpixel_upconv_skips_small_maps():
    m = UpConv(4, 2)
    x = torch.randn(1, 4, 10, 18)  # 180 pixels: below SUBPIXEL_MIN_PIXELS, the plain path for both settings
    a = m(x)
    m.subpixel = False
    assert torch.equal(a, m(x))


@pytest.mark.parametrize("shape", [(1, 3, 322, 578), (2, 3, 66, 66), (1, 1, 3, 3), (2, 5, 7, 40)])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_sliced_mean_filter_is_avg_pool2d_bit_for_bit(shape, dtype):
    """SSIM's 3x3 mean filter as nine shifted slices: avg_pool2d's floats, forward and backward (rc input first)."""
    torch.manual_seed(shape[-1])
    x = torch.rand(shape, dtype=dtype) * 3 - 1
    a, b = x.clone().requires_grad_(), x.clone().requires_grad_()
    ya, yb = F.avg_pool2d(a, 3, 1), mean_filter3(b)
    g = torch.randn_like(ya)
    ya.backward(g)
    yb.backward(g)
    assert torch.equal(ya, yb)
    assert torch.equal(a.grad, b.grad)


def test_ssim_target_takes_the_sliced_filter_with_the_same_numbers():
    torch.manual_seed(3)
    x, y = torch.rand(2, 3, 40, 56), torch.rand(2, 3, 40, 56)
    a, b = x.clone().requires_grad_(), x.clone().requires_grad_()
    d_plain, d_fast = ssim_distance(a, y), ssim_distance(b, SSIMTarget(y))
    assert SSIMTarget(y).fast_mean and not SSIMTarget(y, fast_mean=False).fast_mean
    g = torch.randn_like(d_plain)
    d_plain.backward(g)
    d_fast.backward(g)
    assert torch.equal(d_plain, d_fast) and torch.equal(a.grad, b.grad)


@pytest.fixture(scope="module")
def toy(module_dir):
    return write_rnw_toy(module_dir)


def _trainer(toy, reference: bool) -> Trainer:
    recipe = resolve("rc", SMALL + [f"reference_step={str(reference).lower()}"], mode="rnw")
    return Trainer(recipe, open_dataset(toy["night"]), toy["root"] / f"run_{reference}", dist_.setup("cpu"),
                   open_dataset(toy["day"]), toy["day_model"], progress=False)


def _step(trainer: Trainer, batch: dict) -> tuple[dict, dict[str, torch.Tensor]]:
    """One step's logged scalars and every gradient it left (depth, pose: L; discriminator: L_D)."""
    out = trainer.train_step(batch)
    trainer.step += 1
    grads = {f"{net}.{n}": p.grad.clone() for net in ("depth", "pose", "disc")
             for n, p in getattr(trainer, net).named_parameters()}
    return out, grads


LOSSES = ("loss", "photometric", "smoothness", "g_loss", "d_loss", "sbm_threshold", "mask_share")


def test_fast_step_without_subpixel_is_the_reference_step_bit_for_bit(toy):
    ref, fast = _trainer(toy, reference=True), _trainer(toy, reference=False)
    assert fast.fast and not ref.fast
    set_subpixel(fast.depth, False)
    set_subpixel(fast.day_net, False)
    fast.disc.reuse_fake_forward = False
    for indices in ((0, 1), (2, 1)):  # the second step's daytime frames come from the prefetch thread
        batch = collate([ref.data[i] for i in indices])
        (out_r, grads_r), (out_f, grads_f) = _step(ref, batch), _step(fast, batch)
        assert fast.day_pending is not None and fast.day_pending[0][0] == fast.step
        for k in LOSSES:
            assert out_f[k] == out_r[k], k
        for k, g in grads_r.items():
            assert torch.equal(grads_f[k], g), k
    for a, b in ((ref.depth, fast.depth), (ref.pose, fast.pose), (ref.disc, fast.disc), (ref.day_net, fast.day_net)):
        for (k, x), y in zip(a.state_dict().items(), b.state_dict().values()):
            assert torch.equal(x, y), k


def _grad_rel(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor], net: str) -> float:
    x = torch.cat([g.flatten() for k, g in a.items() if k.startswith(net + ".")])
    y = torch.cat([g.flatten() for k, g in b.items() if k.startswith(net + ".")])
    return float((y - x).norm() / x.norm())


def test_reused_discriminator_forward_keeps_the_step(toy):
    """While the pool returns this step's own maps, the discriminator step takes their scores from L_G's forward.
    From the same state (weights, pool, SBM), each step makes the same pool draws, L_D and L_G to float rounding,
    the depth and pose gradients bit for bit (L_G's gradient reaches disp0 first, as through the joined graph) and
    the discriminator's to batch-shape rounding (the fake maps go through in a batch of B instead of 2B); steps
    whose pool returns a stored map forward the day and pooled maps together, as before."""
    ref, fast = _trainer(toy, reference=True), _trainer(toy, reference=False)
    set_subpixel(fast.depth, False)  # only the reuse differs from the reference step
    set_subpixel(fast.day_net, False)
    assert fast.disc.reuse_fake_forward
    batches: list[int] = []
    fast.disc.register_forward_hook(lambda m, args, out: batches.append(args[0].shape[0]))
    reused = 0
    for step, indices in enumerate(((0, 1), (2, 1), (1, 0), (2, 0), (0, 2))):
        for net in ("depth", "pose", "disc"):  # the reference's state after its previous step
            getattr(fast, net).load_state_dict(getattr(ref, net).state_dict())
        fast.pool.load_state_dict(ref.pool.state_dict())
        fast.sbm.load_state_dict(ref.sbm.state_dict())
        batch = collate([ref.data[i] for i in indices])
        (out_r, grads_r), (out_f, grads_f) = _step(ref, batch), _step(fast, batch)
        reused += batches[-2:] == [2, 2]  # L_G's forward of the fakes, then the day maps alone
        assert batches[-2:] in ([2, 2], [2, 4]), step
        if step == 0:  # an empty pool returns the new maps
            assert batches[-2:] == [2, 2]
        for k in LOSSES:
            assert out_f[k] == pytest.approx(out_r[k], rel=1e-6, abs=1e-12), (step, k)
        for k, g in grads_r.items():
            if not k.startswith("disc."):
                assert torch.equal(grads_f[k], g), (step, k)
        assert _grad_rel(grads_r, grads_f, "disc") < 1e-5, step
        assert all(torch.equal(x, y) for x, y in zip(ref.pool.images, fast.pool.images))
    assert 0 < reused < 5  # both kinds of step were taken


class _PinnedWinners:
    """Stands in for ``min_reprojection`` in the training loop: computes it, records each pixel's winning term
    (reference step) or makes the recorded winners win (fast step), so that the two steps' gradients compare the
    same terms. Where a pixel's two best terms lie within rounding of each other (the tie noise is 1e-5 randn),
    any float re-ordering may change its winner, and one such pixel of the test's 8192 per scale moves the depth
    gradient by ~1e-4 relative L2; ``gaps`` keeps, per changed winner, how far the pinned term is from the best."""

    def __init__(self) -> None:
        self.recorded: list[torch.Tensor] = []
        self.replay: list[torch.Tensor] | None = None
        self.gaps: list[float] = []

    def __call__(self, reprojection, identity, identity_masks=None, noise=None):
        loss, won = min_reprojection(reprojection, identity, identity_masks, noise)
        idt = torch.cat(identity, 1) + noise
        if identity_masks is not None:
            idt = idt * torch.cat(identity_masks, 1)
        both = torch.cat([idt, torch.cat(reprojection, 1)], 1)  # min_reprojection's candidates
        best = both.argmin(1, keepdim=True)
        assert torch.equal(both.gather(1, best), loss)
        if self.replay is None:
            self.recorded.append(best)
            return loss, won
        pinned = self.replay.pop(0)
        changed = pinned != best
        self.gaps += (both.gather(1, pinned) - loss)[changed].tolist()
        return both.gather(1, pinned), (pinned >= idt.shape[1]).to(loss.dtype)


def _in_float64(trainer: Trainer) -> Trainer:
    """The trainer with its networks in float64 (the same parameters, so its optimisers still hold them)."""
    for net in (trainer.depth, trainer.pose, trainer.disc, trainer.day_net):
        net.double()
    return trainer


def _pinned_pair(toy, monkeypatch, dtype: torch.dtype) -> tuple[tuple, tuple]:
    """One step of the reference and of the fast trainer from the same state in ``dtype``, the fast step's
    minimum-reprojection winners pinned to the reference step's: ((losses, gradients) of each)."""
    pins = _PinnedWinners()
    monkeypatch.setattr(loop_module, "min_reprojection", pins)
    ref, fast = _trainer(toy, reference=True), _trainer(toy, reference=False)
    if dtype == torch.float64:  # the same parameters in float64, so the optimisers still hold them
        for net in (ref.depth, ref.pose, ref.disc, ref.day_net, fast.depth, fast.pose, fast.disc, fast.day_net):
            net.double()
    batch = {k: v.to(dtype) if v.is_floating_point() else v for k, v in collate([ref.data[i] for i in (0, 1)]).items()}
    stepped_ref = _step(ref, batch)
    pins.replay = list(pins.recorded)
    stepped_fast = _step(fast, batch)
    assert pins.replay == [] and len(pins.recorded) == 5
    assert len(pins.gaps) <= 4 and all(0 <= g < 1e-5 for g in pins.gaps), pins.gaps
    return stepped_ref, stepped_fast


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32], ids=["float64", "float32"])
def test_fast_step_keeps_losses_and_gradients(toy, monkeypatch, dtype):
    """Every default speed change on, the size-gated forms (four-phase up-convolution, tap-sum heads) forced at
    the test's 64x64, each pixel's minimum-reprojection winner pinned to the reference step's (winners that the
    float re-ordering changes are ties to the tie noise's scale, a gap under 1e-5, and rare):

    - float64: the fast step computes the reference step's function: the losses and every network's gradient
      agree to 1e-6 relative (the issue's bound), where rounding cannot hide a change (they agree to ~1e-14);
    - float32: the losses agree to 1e-6 relative and each network's gradient to 1e-5 relative L2 (float32
      re-ordering moves a deep network's gradient by a few 1e-6; the reference step differs from itself by far
      more between one and two threads)."""
    monkeypatch.setattr(depth_net, "PHASE_MIN_PIXELS", 0)
    monkeypatch.setattr(depth_net, "TAP_SUM_MIN_PIXELS", 0)
    (out_r, grads_r), (out_f, grads_f) = _pinned_pair(toy, monkeypatch, dtype)
    for k in LOSSES:
        assert out_f[k] == pytest.approx(out_r[k], rel=1e-6, abs=1e-12), k
    for net in ("depth", "pose", "disc"):
        assert _grad_rel(grads_r, grads_f, net) < (1e-6 if dtype == torch.float64 else 1e-5), net


def test_keep_freed_memory_takes_glibc_settings():
    import platform

    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        pytest.skip("glibc's mallopt only: elsewhere keep_freed_memory changes nothing and says so")
    assert keep_freed_memory() is True
