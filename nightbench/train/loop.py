"""The training loop of the RNW baseline (day model and RNW), single process or DDP under torchrun.

One iteration, as RNW's released ``models/rnw.py`` training_step: disparity of frame t at five scales, poses
(t->t-1, t->t+1), view synthesis of t from both sources (MCIE-enhanced when on) through each scale's disparity
upsampled to full resolution, photometric loss with minimum reprojection, auto-mask and SBM, edge-aware smoothness
on the (enhanced) target, and with PBR the LSGAN generator term; then one discriminator step on the day model's
disparities of daytime frames vs pooled night disparities.
Outputs in RUN_DIR: recipe.yaml, scalars.csv, previews/step_<n>.png, last.pt (periodic), epoch_<NNN>.pt (every
``epoch_checkpoint_every`` epochs, 0-based NNN as the released checkpoints), best.pt and run.json (the record,
written last: RUN_DIR follows the one output-folder policy of ``nightbench.io.outdir``).
``best.pt`` is the final model (self-supervised training has no ground truth to select on; the paper reports the
model after the last epoch).
"""

from __future__ import annotations

import contextlib
import csv
import io
import sys
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
import yaml
from torch.utils.data import DataLoader
from tqdm import tqdm

from nightbench.datasets.dataset import Dataset, open_dataset, read_rgb
from nightbench.errors import NightbenchError
from nightbench.io import atomic
from nightbench.io.hashing import sha256_file
from nightbench.io.outdir import Flags, OutputDir, OutputSpec, Plan
from nightbench.models.checkpoint import (
    BEST_NAME,
    LAST_NAME,
    build_depth_net,
    build_pose_net,
    load_checkpoint,
    load_depth_net,
    save_checkpoint,
)
from nightbench.models.depth_net import disp_to_depth, set_subpixel
from nightbench.models.discriminator import ImagePool, PatchDiscriminator
from nightbench.models.imagenet import resolve_pretrained, warn_scratch
from nightbench.models.losses import (
    SSIMTarget,
    lsgan_d_loss,
    lsgan_g_loss,
    min_reprojection,
    photometric_error,
    smoothness,
)
from nightbench.models.mcie import apply_mapping, mcie_mapping
from nightbench.models.pose_net import pose_matrix
from nightbench.models.resnet import load_pretrained
from nightbench.models.sbm import StatisticsBasedMask, frame_difference
from nightbench.models.warping import warp_source
from nightbench.provenance import provenance
from nightbench.train import distributed as dist_
from nightbench.train.data import (
    FrameDataset,
    TripletDataset,
    collate,
    epoch_batches,
    reference_batch,
    train_split_name,
)
from nightbench.train.memory import keep_freed_memory
from nightbench.train.recipes import Recipe

SCALAR_COLUMNS = ["step", "epoch", "lr", "loss", "photometric", "smoothness", "g_loss", "d_loss",
                  "sbm_threshold", "mask_share", "seconds"]
DAY_BN_MODES = ("batch", "frozen")  # recipe day_model_bn: the release's behaviour first (the default)
RUN_CONTROL_KEYS = frozenset({"max_steps", "epochs", "log_every", "preview_every", "checkpoint_every", "num_workers",
                              "image_cache_mb", "epoch_checkpoint_every", "reference_step"})
RUN_RECORD = "run.json"  # written last: the run finished (its record under the one output-folder policy)


class Preview(NamedTuple):
    """What a preview image shows of one step (the batch's first sample): the input (3, H, W), the input as the
    losses see it (MCIE-enhanced when on), the pixels a reprojection term won at scale 0 (1, H, W) and the
    scale-0 disparity (1, h, w)."""

    image: torch.Tensor
    enhanced: torch.Tensor
    mask: torch.Tensor
    disparity: torch.Tensor


def full(t: torch.Tensor) -> torch.Tensor:
    """A network output in at least float32: autocast's float16/bfloat16 outputs as float32; float32 as it is (the
    same tensor), and float64 too (the double-precision step of tests/test_train_speed.py)."""
    return t.float() if t.dtype in (torch.float16, torch.bfloat16) else t


def grad_scaler(enabled: bool) -> torch.cuda.amp.GradScaler:
    """CUDA gradient scaler for mixed precision: ``torch.amp.GradScaler`` (torch >= 2.3) or, on older torch,
    ``torch.cuda.amp.GradScaler`` (same state_dict); a no-op when not enabled."""
    if hasattr(torch.amp, "GradScaler"):
        return torch.amp.GradScaler("cuda", enabled=enabled)
    return torch.cuda.amp.GradScaler(enabled=enabled)


def adam(params: list[torch.nn.Parameter], lr: float) -> torch.optim.Adam:
    """Adam as RNW's code builds it (default betas and eps, no weight decay), in PyTorch's fused kernel where this
    torch has one for the parameters' device (CPU from torch 2.4): the same update, about 3x faster on CPU than
    the per-parameter loop; older versions fall back to the multi-tensor kernel."""
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except RuntimeError:
        return torch.optim.Adam(params, lr=lr, foreach=True)


def check_pbr_inputs(day_dataset: Dataset | None, day_model: str | Path | None) -> None:
    """PBR's real samples need a daytime dataset and a day model."""
    if day_dataset is None or day_model is None:
        raise NightbenchError("PBR needs --day-dataset and --day-model (or switch it off: --set pbr=false)")


def learning_rate(recipe: Recipe, step: int, epoch: int) -> float:
    """Linear warm-up from lr_start to lr over warmup_iters, times lr_decay per passed lr_decay_epochs."""
    lr, warm = recipe.lr, recipe.warmup_iters
    if warm > 0 and step < warm:
        lr = recipe.lr_start + (lr - recipe.lr_start) * step / warm
    n_decay = sum(1 for e in recipe.lr_decay_epochs if epoch >= e)
    return lr * recipe.lr_decay ** n_decay


class Trainer:
    """Holds networks, optimisers and running state; ``run()`` trains until epochs or max_steps are done."""

    last_preview: Preview | None = None  # the latest step's preview tensors (previews/step_<n>.png), by train_step

    def __init__(self, recipe: dict[str, Any], dataset: Dataset, out: Path, ctx: dist_.Context,
                 day_dataset: Dataset | None = None, day_model: str | Path | None = None, progress: bool = True,
                 initialise: bool = True):
        self.dataset, self.out, self.ctx, self.progress = dataset, Path(out), ctx, progress
        self.cfg = r = Recipe.from_mapping(recipe)  # what the code reads; checkpoints keep the mapping
        self.recipe = r.as_dict()
        self.mode = r.mode
        self.seed = r.seed
        self.dev = ctx.device
        self.amp = r.amp and self.dev.type == "cuda"
        # the speed changes of docs/baseline.md "Training speed" (same numbers to float rounding); reference_step
        # computes each iteration as before them
        self.fast = not r.reference_step
        if self.fast:
            keep_freed_memory()
        torch.manual_seed(self.seed)
        self.width, self.height = r.width, r.height
        night = "night" if self.mode == "rnw" else "day"
        cache_mb = r.image_cache_mb
        self.data = TripletDataset(dataset, train_split_name(dataset, night), self.width, self.height,
                                   r.flip, self.seed, cache_mb, r.intrinsics)
        self.pbr = r.pbr
        self.day_bn = r.day_model_bn
        if self.day_bn not in DAY_BN_MODES:
            raise NightbenchError(f"unknown day_model_bn '{self.day_bn}' (choose {' or '.join(DAY_BN_MODES)})")
        self.day_model_path = str(day_model) if day_model else None
        if self.pbr:  # checked before anything costly (ImageNet weights) happens
            check_pbr_inputs(day_dataset, day_model)
            self.day_net = self._load_day_model(day_model)
            set_subpixel(self.day_net, self.fast)
        depth, pose = build_depth_net(self.recipe), build_pose_net(self.recipe)
        set_subpixel(depth, self.fast)
        if initialise:  # a resumed run takes every weight from last.pt
            self._initialise(depth.encoder, pose.encoder)
        self.depth = dist_.wrap(depth.to(self.dev), ctx)
        self.pose = dist_.wrap(pose.to(self.dev), ctx)
        self.g_params = list(self.depth.parameters()) + list(self.pose.parameters())
        self.optim_g = adam(self.g_params, learning_rate(r, 0, 0))
        self.scaler_g = grad_scaler(self.amp)
        self.sbm = StatisticsBasedMask(r.sbm_epsilon, r.sbm_beta) if r.sbm else None
        self.noise = torch.Generator().manual_seed(self.seed + 4242)
        if self.pbr:
            self.day_data = FrameDataset(day_dataset, train_split_name(day_dataset, "day"), self.width, self.height,
                                         r.flip, self.seed, cache_mb)
            self.disc = dist_.wrap(PatchDiscriminator(r.pbr_coords).to(self.dev), ctx)
            self.optim_d = adam(list(self.disc.parameters()), learning_rate(r, 0, 0))
            self.scaler_d = grad_scaler(self.amp)
            self.pool = ImagePool(r.pool_size, self.seed + 99)
            self.day_prefetch = ThreadPoolExecutor(1, "day-references") if self.fast else None
            self.day_pending: tuple[tuple[int, int, int], Future] | None = None
        self.step = self.epoch = self.batch_in_epoch = 0
        self.rows: list[dict[str, Any]] = []
        crop = None if self.data.crop is None else self.data.crop.as_dict()  # as the checkpoint stores it
        self.input_spec = {"crop": crop, "width": self.width, "height": self.height,
                           "source_size": _source_size(dataset, self.data.items[0][1])}
        published = r.published_world_size
        if ctx.is_main and published and int(published) != ctx.world:
            bs = r.batch_size
            print(f"note: {ctx.world} process(es) x batch {bs} = {ctx.world * bs} images per iteration; the published "
                  f"run used {published} GPUs x {bs} = {int(published) * bs}", file=sys.stderr)

    # --- state ---------------------------------------------------------------------------------
    def _initialise(self, depth_encoder: torch.nn.Module, pose_encoder: torch.nn.Module) -> None:
        """ImageNet (or a local file, or nothing) for both encoders, as the recipe's (pose_)pretrained say."""
        r, scratch = self.cfg, []
        for what, key, encoder, layers in (("the depth encoder", "pretrained", depth_encoder, r.encoder_layers),
                                           ("the pose encoder", "pose_pretrained", pose_encoder, r.pose_layers)):
            path = resolve_pretrained(getattr(r, key), int(layers), self.progress and self.ctx.is_main)
            if path is None:
                scratch.append(what)
            else:
                load_pretrained(encoder, path)
        if scratch and self.ctx.is_main:
            warn_scratch(" and ".join(scratch))

    def _load_day_model(self, path: str | Path) -> torch.nn.Module:
        """The frozen day model for PBR's references; refused unless it is a day model trained at this run's
        resolution and crop (its disparities are what the discriminator calls real)."""
        state = load_checkpoint(path)
        if state.get("mode") != "day":
            raise NightbenchError(f"--day-model must be a day model (nightbench train day), this checkpoint is a "
                                  f"'{state.get('mode')}' model", path)
        spec = state.get("input") or {}
        have = (spec.get("width"), spec.get("height"), spec.get("crop"))
        want = (self.width, self.height, None if self.data.crop is None else self.data.crop.as_dict())
        if have != want:
            raise NightbenchError(f"day model was trained at {have[0]}x{have[1]} with crop {have[2]}, this run trains "
                                  f"at {want[0]}x{want[1]} with crop {want[2]}: train the day model with the same "
                                  "resolution and crop", path)
        with torch.random.fork_rng(devices=[]):  # building it must not move the seed of the trained networks
            net = load_depth_net(state, path).to(self.dev)
        for p in net.parameters():
            p.requires_grad_(False)
        return net

    def state_dict(self) -> dict[str, Any]:
        u = dist_.unwrap
        state: dict[str, Any] = {
            "mode": self.mode, "recipe": self.recipe, "input": self.input_spec, "step": self.step,
            "epoch": self.epoch, "batch_in_epoch": self.batch_in_epoch,
            "dataset": {**self.dataset.identity()}, "day_model": self.day_model_path,
            "day_dataset": str(self.day_data.dataset.root) if self.pbr else None,
            "models": {"depth": u(self.depth).state_dict(), "pose": u(self.pose).state_dict()},
            "optimizers": {"g": self.optim_g.state_dict()}, "scaler": {"g": self.scaler_g.state_dict()},
            "sbm": self.sbm.state_dict() if self.sbm else None,
            "rng": {"torch": torch.get_rng_state(), "noise": self.noise.get_state()},
        }
        if self.pbr:
            state["models"]["disc"] = u(self.disc).state_dict()
            state["optimizers"]["d"] = self.optim_d.state_dict()
            state["scaler"]["d"] = self.scaler_d.state_dict()
            state["pool"] = self.pool.state_dict()
            state["day_bn"] = {k: v.detach().clone() for k, v in self.day_net.named_buffers()}
        return state

    def model_state(self) -> dict[str, Any]:
        """What prediction and the next stage need: networks, recipe and input spec (no optimiser state)."""
        full = self.state_dict()
        return {k: full[k] for k in ("mode", "recipe", "input", "step", "epoch", "dataset", "day_model", "models")}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        u = dist_.unwrap
        u(self.depth).load_state_dict(state["models"]["depth"])
        try:
            u(self.pose).load_state_dict(state["models"]["pose"])
        except RuntimeError:
            raise NightbenchError("this run's pose network is of an earlier definition (torchvision trunk with "
                                  "max-pool); it cannot be resumed: start a new run", self.out / LAST_NAME) from None
        self.optim_g.load_state_dict(state["optimizers"]["g"])
        self.scaler_g.load_state_dict(state["scaler"]["g"])
        if self.sbm and state.get("sbm"):
            self.sbm.load_state_dict(state["sbm"])
        if self.pbr:
            u(self.disc).load_state_dict(state["models"]["disc"])
            self.optim_d.load_state_dict(state["optimizers"]["d"])
            self.scaler_d.load_state_dict(state["scaler"]["d"])
            self.pool.load_state_dict(state["pool"])
            buffers = dict(self.day_net.named_buffers())
            for k, v in (state.get("day_bn") or {}).items():
                buffers[k].copy_(v)
        torch.set_rng_state(state["rng"]["torch"])
        self.noise.set_state(state["rng"]["noise"])
        self.step, self.epoch = int(state["step"]), int(state["epoch"])
        self.batch_in_epoch = int(state["batch_in_epoch"])
        csv_path = self.out / "scalars.csv"
        if csv_path.is_file():
            with open(csv_path, newline="") as fh:
                self.rows = [row for row in csv.DictReader(fh) if int(row["step"]) <= self.step]

    # --- one iteration -------------------------------------------------------------------------
    def train_step(self, batch: dict[str, torch.Tensor]) -> dict[str, Any]:
        """One generator step (depth + pose, and L_G with PBR) and, with PBR, one discriminator step.

        batch: ``images`` (B, 3, 3, H, W) frames (t-1, t, t+1) RGB in [0, 1], ``K`` (B, 3, 3) pixels. Returns the
        logged scalars; the step's preview tensors are kept in :attr:`last_preview`."""
        r, dev = self.cfg, self.dev
        lr = self._set_learning_rate()
        self.depth.train()
        self.pose.train()
        imgs = batch["images"].to(dev, non_blocking=True)
        K = batch["K"].to(dev)
        prev, cur, nxt = imgs[:, 0], imgs[:, 1], imgs[:, 2]
        with torch.autocast(device_type=dev.type, enabled=self.amp):
            disps = self.depth(cur)
            # one pose-network call per pair (models/disp_net.py predict_poses): BatchNorm sees one pair at a time
            poses = self.pose(torch.cat([prev, cur], 1), torch.cat([cur, nxt], 1))
        (aa_p, t_p), (aa_n, t_n) = [(full(a), full(t)) for a, t in poses]
        T_src_tgt = [pose_matrix(aa_p, t_p, invert=True), pose_matrix(aa_n, t_n, invert=False)]
        terms = self._view_synthesis_losses(cur, [prev, nxt], disps, T_src_tgt, K)
        loss = terms["photometric"] + terms["smoothness"]
        out = {"lr": lr, "photometric": float(terms["photometric"].detach()),
               "smoothness": float(terms["smoothness"].detach()), "sbm_threshold": terms["threshold"],
               "mask_share": float(1 - terms["won"].mean()), "g_loss": float("nan"), "d_loss": float("nan")}
        disp0 = full(disps[0])
        view_loss, fake_scores, grad_disp0 = loss, None, None
        if self.pbr:
            ref = self._reference_disparity(cur.shape[0])
            # the discriminator step's fake maps, drawn now (the pool has its own generator: the same draws and
            # maps as after the generator step); own[i]: map i is this step's own
            fake, own = self.pool.query_sources(disp0.detach())
            # L_G's gradient reaches the discriminator's weights too, and the discriminator step clears it: the
            # fast step skips computing it (and DDP's reduction of it) by calling the network outside DDP
            disc = dist_.unwrap(self.disc) if self.fast else self.disc
            # when every pooled map is this step's own, the discriminator step would forward the same maps through
            # the same weights (instance norm: each map's scores are its own): the fast step forwards them once, on
            # a leaf whose graph to the weights is kept for that step, and hands L_G's gradient at the leaf to the
            # generator's backward
            reuse = self.fast and disc.reuse_fake_forward and all(own)
            x = disp0.detach().requires_grad_() if reuse else disp0
            with torch.autocast(device_type=dev.type, enabled=self.amp):
                scores = full(disc(x))
                g_loss = lsgan_g_loss(scores)
            if reuse:
                fake_scores = scores
                (grad_disp0,) = torch.autograd.grad(self.scaler_g.scale(r.g_weight * g_loss), x, retain_graph=True)
            loss = loss + r.g_weight * g_loss
            out["g_loss"] = float(g_loss.detach())
        self.optim_g.zero_grad(set_to_none=True)
        if grad_disp0 is None:
            self.scaler_g.scale(loss).backward(inputs=self.g_params if self.fast else None)
        else:  # the same gradients: L_G's arrives at disp0 first, as it does through the joined graph
            torch.autograd.backward([self.scaler_g.scale(view_loss), disp0], [None, grad_disp0], inputs=self.g_params)
        self.scaler_g.step(self.optim_g)
        self.scaler_g.update()
        if self.pbr:
            out["d_loss"] = self._discriminator_step(ref, fake, fake_scores)
        out["loss"] = float(loss.detach())
        self.last_preview = Preview(cur[0], terms["enhanced"][0], terms["won"][0], disps[0][0].detach())
        return out

    def _set_learning_rate(self) -> float:
        """This step's learning rate (the recipe's schedule), set on every optimiser; returns it."""
        lr = learning_rate(self.cfg, self.step, self.epoch)
        for opt in [self.optim_g] + ([self.optim_d] if self.pbr else []):
            for g in opt.param_groups:
                g["lr"] = lr
        return lr

    def _view_synthesis_losses(self, cur: torch.Tensor, sources: list[torch.Tensor], disps: dict[int, torch.Tensor],
                               T_src_tgt: list[torch.Tensor], K: torch.Tensor) -> dict[str, Any]:
        """The released compute_disp_losses: per scale, the minimum reprojection (auto-mask, SBM) of the target
        (B, 3, H, W) from each source through that scale's disparity upsampled to (H, W), plus the smoothness term,
        each divided by the number of scales; MCIE-enhanced frames in every loss term when on. Returns
        photometric and smoothness (scalar tensors), threshold (SBM, float), won (B, 1, H, W: pixels won by a
        reprojection term at scale 0) and enhanced (the target as the losses see it)."""
        r, dev = self.cfg, self.dev
        b, _, h, w = cur.shape
        if r.mcie:  # one mapping from the target, applied to target and sources; network inputs stay raw
            gamma = mcie_mapping(cur, r.mcie_sigma)
            cur_p, src_p = apply_mapping(cur, gamma), [apply_mapping(s, gamma) for s in sources]
        else:
            cur_p, src_p = cur, sources
        target = SSIMTarget(cur_p) if self.fast else cur_p  # the target's SSIM statistics, once per step
        identity = [photometric_error(s, target) for s in src_p] if r.automask else None
        diffs = [frame_difference(cur_p, s) for s in src_p] if self.sbm is not None else None
        # every scale observes the same d_ts: the fast step takes their percentiles once
        percentiles = self.sbm.percentiles(diffs) if self.sbm is not None and self.fast else None
        scales = [int(s) for s in r.scales]
        photometric, smooth_total = 0.0, 0.0
        won, threshold = None, float("nan")
        for s in scales:
            disp = full(disps[s])
            disp_full = disp if s == 0 else F.interpolate(disp, (h, w), mode="bilinear", align_corners=False)
            depth = disp_to_depth(disp_full, r.min_depth, r.max_depth)
            reps = [photometric_error(warp_source(sp, depth, T, K), target) for sp, T in zip(src_p, T_src_tgt)]
            idt, masks, noise = identity, None, None
            if self.sbm is not None:  # the released code updates the EWMA at every scale, once per source
                threshold = self.sbm.observe(diffs, percentiles)
                masks = self.sbm.masks(diffs)
                if idt is None:  # SBM without auto-mask: a removed pixel still needs a zero term to win
                    idt = [torch.full_like(m, 1e4) for m in masks]
            if identity is not None:
                noise = 1e-5 * torch.randn((b, len(identity), h, w), generator=self.noise).to(dev)
            loss_map, won_s = min_reprojection(reps, idt, masks, noise)
            if s == 0:
                won = won_s
            color = cur_p if s == 0 else F.interpolate(cur_p, disp.shape[-2:], mode="area")
            photometric = photometric + loss_map.mean() / len(scales)
            smooth_total = smooth_total + r.smoothness * smoothness(disp, color) / 2 ** s / len(scales)
        return {"photometric": photometric, "smoothness": smooth_total, "threshold": threshold, "won": won,
                "enhanced": cur_p}

    def _discriminator_step(self, ref: torch.Tensor, fake: torch.Tensor, fake_scores: torch.Tensor | None = None
                            ) -> float:
        """One discriminator step on real ``ref`` and pooled fake (night) disparities ``fake`` (B, 1, H, W, both
        without gradient); returns L_D. ``fake_scores``: the discriminator's scores of ``fake`` (B, 1, h, w) already
        computed with these weights and with their graph to them (L_G's forward of the step's own maps); then only
        ``ref`` is forwarded and the backward reaches the discriminator's weights only."""
        with torch.autocast(device_type=self.dev.type, enabled=self.amp):
            if fake_scores is None:
                scores = full(self.disc(torch.cat([ref, fake], 0)))
                real_scores, fake_scores = scores[: ref.shape[0]], scores[ref.shape[0]:]
                inputs = None
            else:
                real_scores = full(self.disc(ref))
                inputs = list(self.disc.parameters())
        d_loss = lsgan_d_loss(real_scores, fake_scores)
        self.optim_d.zero_grad(set_to_none=True)
        self.scaler_d.scale(self.cfg.d_weight * d_loss).backward(inputs=inputs)
        self.scaler_d.step(self.optim_d)
        self.scaler_d.update()
        return float(d_loss.detach())

    @torch.no_grad()
    def _reference_disparity(self, batch_size: int) -> torch.Tensor:
        """PBR's real samples: the frozen day model's scale-0 disparity (B, 1, H, W) on unpaired daytime frames.

        ``day_model_bn: batch`` (the release under Lightning 1.x, whose per-epoch ``.train()`` reaches the frozen
        day model): BatchNorm uses the day batch's statistics and updates its running buffers, without gradients;
        ``frozen``: eval mode (running statistics, buffers unchanged)."""
        self.day_net.train(self.day_bn == "batch")
        key = (self.step, self.epoch, batch_size)
        pending, self.day_pending = self.day_pending, None
        images = pending[1].result() if pending is not None and pending[0] == key else self._day_images(*key)
        if self.day_prefetch is not None:  # the next step's frames load while this step computes
            after = (self.step + 1, self.epoch, batch_size)
            self.day_pending = (after, self.day_prefetch.submit(self._day_images, *after))
        dtype = next(self.day_net.parameters()).dtype  # float32 (float64 in the double-precision step test)
        return full(self.day_net(images.to(self.dev, dtype))[0])

    def _day_images(self, step: int, epoch: int, batch_size: int) -> torch.Tensor:
        """The daytime frames (B, 3, H, W) of ``step`` (``reference_batch``), flipped as in ``epoch``."""
        idx = reference_batch(len(self.day_data), batch_size, step, self.seed, self.ctx.rank)
        return torch.stack([self.day_data.image(i, epoch) for i in idx])

    # --- the loop ------------------------------------------------------------------------------
    def run(self) -> Path:
        r, ctx = self.cfg, self.ctx
        bs, epochs = r.batch_size, r.epochs
        per_epoch = len(epoch_batches(len(self.data), bs, 0, self.seed, ctx.rank, ctx.world))
        if per_epoch == 0:
            raise NightbenchError(f"{len(self.data)} training triplets cannot fill one batch of {bs} x "
                                  f"{ctx.world} process(es); lower batch_size", self.dataset.root)
        total = epochs * per_epoch
        if r.max_steps is not None:
            total = min(total, r.max_steps)
        bar = tqdm(total=total, initial=min(self.step, total), desc=f"train {self.mode}", unit="it",
                   file=sys.stderr, disable=not (self.progress and ctx.is_main), dynamic_ncols=True)
        t0 = time.perf_counter()
        while self.epoch < epochs and self.step < total:
            self.data.set_epoch(self.epoch)
            if self.pbr:
                self.day_data.set_epoch(self.epoch)
            batches = epoch_batches(len(self.data), bs, self.epoch, self.seed, ctx.rank, ctx.world)
            loader = DataLoader(self.data, batch_sampler=batches[self.batch_in_epoch:], collate_fn=collate,
                                num_workers=r.num_workers, pin_memory=self.dev.type == "cuda",
                                generator=torch.Generator().manual_seed(self.seed + self.epoch))
            for batch in loader:
                out = self.train_step(batch)
                self.step += 1
                self.batch_in_epoch += 1
                bar.update(1)
                bar.set_postfix(loss=f"{out['loss']:.4f}", pe=f"{out['photometric']:.4f}")
                if self.step % r.log_every == 0 or self.step == total:
                    self._log(out, time.perf_counter() - t0)
                if ctx.is_main and r.preview_every > 0 and self.step % r.preview_every == 0:
                    self._preview(self.last_preview)
                if r.checkpoint_every > 0 and self.step % r.checkpoint_every == 0:
                    self._save(LAST_NAME)
                if self.step >= total:
                    break
            if self.batch_in_epoch >= len(batches):
                self.epoch += 1
                self.batch_in_epoch = 0
                every = r.epoch_checkpoint_every
                if ctx.is_main and every > 0 and self.epoch % every == 0:  # as Lightning's every_n_epochs
                    save_checkpoint(self.out / f"epoch_{self.epoch - 1:03d}.pt", self.model_state())
                if r.checkpoint_every > 0:
                    self._save(LAST_NAME)
        bar.close()
        if self.pbr and self.day_prefetch is not None:  # later steps (if any) load their frames in the step
            self.day_prefetch.shutdown(cancel_futures=True)
            self.day_prefetch, self.day_pending = None, None
        self._save(LAST_NAME)
        if ctx.is_main:
            save_checkpoint(self.out / BEST_NAME, self.model_state())
            atomic.write_json(self.out / RUN_RECORD, {
                "format": "nightbench-run", "mode": self.mode,
                "provenance": provenance(f"nightbench train {self.mode}", {"recipe": self.recipe}),
                "dataset": self.dataset.identity(), "day_model": self.day_model_path,
                "steps": self.step, "epochs_done": self.epoch, "world_size": ctx.world,
                "best": {"path": BEST_NAME, "sha256": sha256_file(self.out / BEST_NAME),
                         "selection": "final model (last step)"}})
        dist_.barrier(ctx)
        return self.out

    def _save(self, name: str) -> None:
        if self.ctx.is_main:
            save_checkpoint(self.out / name, self.state_dict())
        dist_.barrier(self.ctx)

    def _log(self, out: dict[str, Any], seconds: float) -> None:
        row = {k: out.get(k, "") for k in SCALAR_COLUMNS}
        row.update(step=self.step, epoch=self.epoch, seconds=round(seconds, 3))
        self.rows.append(row)
        if self.ctx.is_main:
            buf = io.StringIO()
            w = csv.DictWriter(buf, fieldnames=SCALAR_COLUMNS, lineterminator="\n")
            w.writeheader()
            for rr in self.rows:
                w.writerow({k: (repr(float(v)) if isinstance(v, float) else v) for k, v in rr.items()})
            atomic.write_text(self.out / "scalars.csv", buf.getvalue())

    def _preview(self, preview: Preview | None) -> None:
        if preview is not None:
            atomic.write_image(self.out / "previews" / f"step_{self.step:07d}.png", preview_image(*preview))


def preview_image(image: torch.Tensor, enhanced: torch.Tensor, mask: torch.Tensor, disp: torch.Tensor) -> np.ndarray:
    """2x2 BGR mosaic uint8: input | enhanced input / loss mask (white = kept) | disparity (magma colours)."""
    import cv2

    def rgb(t: torch.Tensor) -> np.ndarray:
        return (t.detach().float().clamp(0, 1).permute(1, 2, 0).cpu().numpy() * 255).round().astype(np.uint8)

    h, w = image.shape[-2:]
    m = (mask.detach().float().cpu().numpy()[0] * 255).astype(np.uint8)
    d = disp.float().cpu().numpy()[0]
    d = cv2.resize(d, (w, h), interpolation=cv2.INTER_LINEAR)
    d = ((d - d.min()) / max(float(d.max() - d.min()), 1e-8) * 255).astype(np.uint8)
    tiles = [cv2.cvtColor(rgb(image), cv2.COLOR_RGB2BGR), cv2.cvtColor(rgb(enhanced), cv2.COLOR_RGB2BGR),
             cv2.cvtColor(m, cv2.COLOR_GRAY2BGR), cv2.applyColorMap(d, cv2.COLORMAP_MAGMA)]
    return np.vstack([np.hstack(tiles[:2]), np.hstack(tiles[2:])])


def _source_size(dataset: Dataset, frame) -> list[int]:
    """(width, height) of the stored images the training crop refers to."""
    if frame.width and frame.height:
        return [int(frame.width), int(frame.height)]
    im = read_rgb(frame.image_path)
    return [int(im.shape[1]), int(im.shape[0])]


def require_training_part(dataset: Dataset, condition: str) -> None:
    """Refuse, in one line and before the run folder is touched, a dataset built for evaluation only (``nightbench
    build ... --only test``, ns-md4all, NS-Night from v1.0-mini with the defaults): its record says
    ``training_part: false``, or it has no training split (``train`` or ``<condition>_train``; RNW's nuScenes root
    may hold only another condition's)."""
    names = dataset.split_names
    trains = [n for n in names if n == "train" or n.endswith("_train")]
    only_other = f"{condition}_test" in names and f"{condition}_train" not in names and "train" not in names
    if dataset.meta.get("training_part") is False or not trains or only_other:
        raise NightbenchError(f"this dataset has no training part (splits: {', '.join(names) or 'none'}): it was "
                              "built for evaluation only (--only test); build it with training frames to train on it",
                              dataset.root)


def _policy_parameters(recipe: dict[str, Any]) -> dict[str, Any]:
    """What the output-folder policy compares for a run: its mode and run-control keys. The rest of the recipe
    cannot change on ``--resume`` (:func:`train` refuses other overrides before), and an older run's recipe gains
    later keys at their defaults, so comparing it whole would refuse old runs for keys they never had."""
    return {"mode": recipe.get("mode"), **{k: recipe.get(k) for k in sorted(RUN_CONTROL_KEYS)}}


def _recorded_run(record: Mapping[str, Any]) -> dict[str, Any] | None:
    """The policy's parameters of a finished run, from the recipe run.json records (None when unreadable)."""
    recipe = ((record.get("provenance") or {}).get("parameters") or {}).get("recipe")
    try:
        return _policy_parameters(Recipe.from_mapping(recipe).as_dict())
    except (NightbenchError, TypeError, ValueError, AttributeError):
        return None


# RUN_DIR under the one output-folder policy (nightbench.io.outdir): run.json is the record, written last; --force
# deletes what a run wrote (a run killed before its first last.pt cannot be resumed) and starts over. A finished run
# resumed with other run-control keys (e.g. a larger max_steps) trains on; last.pt alone marks a run of a nightbench
# that wrote no state file.
RUN_OUTPUT = OutputSpec(what="training run", record=RUN_RECORD, marks=(LAST_NAME,), may_change=RUN_CONTROL_KEYS,
                        owned=("recipe.yaml", "scalars.csv", "previews/*.png", LAST_NAME, BEST_NAME, "epoch_*.pt"),
                        parameters_of=_recorded_run)


@dataclass
class _RunInputs:
    """What a run trains with, resolved and checked before its folder is touched."""

    recipe: dict[str, Any]
    dataset: Dataset
    day_dataset: Dataset | None
    day_model: str | Path | None
    state: dict[str, Any] | None  # last.pt of a resumed run


def _resumed(mode: str, out: Path, overrides: Sequence[str]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(last.pt, the recipe it continues with): the checkpoint's recipe (an older one gains the keys added since,
    at their defaults) with ``overrides`` of run-control keys only."""
    from nightbench.train.recipes import apply_overrides

    state = load_checkpoint(out / LAST_NAME)
    if state["mode"] != mode:
        raise NightbenchError(f"this run trains '{state['mode']}', not '{mode}'", out / LAST_NAME)
    bad = [o.split("=", 1)[0] for o in overrides if o.split("=", 1)[0] not in RUN_CONTROL_KEYS]
    if bad:
        keys = ", ".join(sorted(RUN_CONTROL_KEYS))
        raise NightbenchError(f"on --resume only run-control keys can change ({keys}), not {', '.join(bad)}", out)
    return state, apply_overrides(Recipe.from_mapping(state["recipe"], out / LAST_NAME).as_dict(), overrides)


def _run_inputs(mode: str, dataset: str | Path | None, out: Path, recipe: dict[str, Any] | None,
                day_dataset: str | Path | None, day_model: str | Path | None, resume: bool,
                overrides: Sequence[str]) -> _RunInputs:
    """The recipe, datasets and day model of a run (of a resumed one: from its last.pt unless given), every key,
    type and dataset checked."""
    state = None
    if resume:
        state, recipe = _resumed(mode, out, overrides)
        dataset = dataset or state["dataset"]["root"]
        day_dataset = day_dataset or state.get("day_dataset")
        day_model = day_model or state.get("day_model")
    elif recipe is None:
        raise NightbenchError("no recipe given")
    cfg = Recipe.from_mapping(recipe)
    if dataset is None:
        raise NightbenchError("no dataset given (--dataset)")
    ds = open_dataset(dataset)
    require_training_part(ds, "night" if cfg.mode == "rnw" else "day")
    day_ds = open_dataset(day_dataset) if (cfg.pbr and day_dataset) else None
    if day_ds is not None:
        require_training_part(day_ds, "day")
    if cfg.pbr:
        check_pbr_inputs(day_ds, day_model)
    return _RunInputs(recipe, ds, day_ds, day_model if cfg.pbr else None, state)


def train(mode: str, dataset: str | Path | None, out: str | Path, recipe: dict[str, Any] | None = None,
          day_dataset: str | Path | None = None, day_model: str | Path | None = None, resume: bool = False,
          overrides: list[str] | tuple[str, ...] = (), device: str | None = None, progress: bool = True,
          force: bool = False) -> Path:
    """Train the day model or RNW into ``out`` (RUN_DIR); with ``resume`` continue RUN_DIR/last.pt exactly, with
    ``force`` delete what an earlier run wrote there and start over.

    ``recipe`` is a resolved recipe (``nightbench.train.recipes.resolve``); on resume it comes from the
    checkpoint and ``overrides`` may change only run-control keys (max_steps, epochs, log_every, ...). RUN_DIR
    follows the one output-folder policy (docs/architecture.md, :data:`RUN_OUTPUT`): a new run needs a missing or
    empty folder; ``resume`` of a run that finished with the same run-control keys changes nothing (reported on
    stderr), with other ones it trains on. Under DDP every process checks the folder and the first one writes.
    """
    out = Path(out)
    ctx = dist_.setup(device)
    try:
        run = _run_inputs(mode, dataset, out, recipe, day_dataset, day_model, resume, overrides)
        folder = OutputDir(out, RUN_OUTPUT, _policy_parameters(run.recipe), Flags(resume=resume, force=force))
        plan = folder.check()  # in every process, before the first one writes
        dist_.barrier(ctx)
        if plan is Plan.KEEP:
            if progress and ctx.is_main:
                print(folder.kept_message(), file=sys.stderr)
            return out
        with folder if ctx.is_main else contextlib.nullcontext():
            trainer = Trainer(run.recipe, run.dataset, out, ctx, run.day_dataset, run.day_model, progress,
                              initialise=run.state is None)
            if run.state is not None:
                trainer.load_state_dict(run.state)
            if ctx.is_main:
                atomic.write_text(out / "recipe.yaml", yaml.safe_dump(run.recipe, sort_keys=True))
            trainer.run()  # run.json, the record, last
            if ctx.is_main:
                folder.complete()
        return out
    finally:
        dist_.teardown(ctx)
