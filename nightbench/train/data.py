"""Training data from a :class:`nightbench.datasets.Dataset` of either layout: triplets (t-1, t, t+1) inside
continuous runs for self-supervised training, single frames for PBR's daytime references.

Every image is cropped by ``Dataset.train_crop`` (when set), resized to the recipe's (width, height) with
area interpolation, and optionally flipped horizontally. The 3x3 intrinsics follow each step by the recipe's
``intrinsics`` rule: ``release`` (the default) as RNW's ``transforms/cv2_transforms.py`` (crop: c -= offset;
resize: the first two rows of K times the scale, c = c s; flip: cx = W - cx), or ``pixel-centre`` (pixel
centres at integer coordinates: resize c = (c + 0.5) s - 0.5, flip cx = W - 1 - cx), which is exact geometry.
Augmentation draws come from (seed, epoch, index), so any worker count and a resumed run see the same data.
Prepared (cropped, resized) frames are kept in memory up to ``cache_mb`` per process: each frame is read three
times per epoch (as t-1, t and t+1), and decoding a full 1280x960 PNG costs more than a small training step.
"""

from __future__ import annotations

import hashlib

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset as TorchDataset

from nightbench import facts
from nightbench.datasets.dataset import Dataset, Frame, read_rgb
from nightbench.errors import NightbenchError
from nightbench.geometry.crops import Crop
from nightbench.models.inference import crop_and_resize

RELEASE, PIXEL_CENTRE = "release", "pixel-centre"
INTRINSICS_RULES = (RELEASE, PIXEL_CENTRE)


def check_intrinsics_rule(rule: str) -> str:
    """``rule`` if it names an intrinsics rule (release, pixel-centre), else a one-line error."""
    if rule not in INTRINSICS_RULES:
        raise NightbenchError(f"unknown intrinsics rule '{rule}' (choose {' or '.join(INTRINSICS_RULES)})")
    return rule


def prepare_image(rgb: np.ndarray, K: np.ndarray, crop: Crop | None, width: int, height: int,
                  path: object = None, interpolation: int = cv2.INTER_AREA,
                  rule: str = RELEASE) -> tuple[np.ndarray, np.ndarray]:
    """Crop (pixels of the stored image) then resize an RGB uint8 image (OpenCV ``interpolation``:
    area for training, bilinear for prediction as RNW's test scripts); returns (image (height, width, 3) uint8,
    K (3, 3) float64 of the result, principal point by ``rule``: see the module docstring)."""
    check_intrinsics_rule(rule)
    K = crop.intrinsics(K) if crop is not None else np.array(K, dtype=np.float64, copy=True)
    h0, w0 = (crop.height, crop.width) if crop is not None else rgb.shape[:2]
    rgb = crop_and_resize(rgb, crop, width, height, interpolation, path)
    if (w0, h0) != (width, height):
        sx, sy = width / w0, height / h0
        if rule == RELEASE:  # ResizeWithIntrinsic: K[0, :] *= sx, K[1, :] *= sy
            K[0] *= sx
            K[1] *= sy
        else:
            K[0, 0] *= sx
            K[1, 1] *= sy
            K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
            K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    return rgb, K


def flip_intrinsics(K: np.ndarray, width: int, rule: str = RELEASE) -> np.ndarray:
    """Intrinsics of the horizontally flipped image (width W): cx -> W - cx (``release``,
    RandomHorizontalFlipWithIntrinsic) or W - 1 - cx (``pixel-centre``)."""
    K = np.array(K, dtype=np.float64, copy=True)
    K[0, 2] = width - K[0, 2] if check_intrinsics_rule(rule) == RELEASE else width - 1 - K[0, 2]
    return K


def training_crop(dataset: Dataset) -> Crop | None:
    """The crop training applies: ``Dataset.train_crop``; for RobotCar in RNW's layout (no dataset.json to
    carry it) RNW's 1152x640 crop when the stored images are the full 1280x960 frames."""
    if dataset.train_crop is not None or dataset.kind != "robotcar" or not dataset.layout.startswith("rnw"):
        return dataset.train_crop
    frames = dataset.frames()
    if frames and frames[0].image_path.is_file():
        h, w = read_rgb(frames[0].image_path).shape[:2]
        if (w, h) == facts.ROBOTCAR_IMAGE_SIZE:
            return facts.RNW_ROBOTCAR_CROP
    return None


def train_split_name(dataset: Dataset, prefer: str = "") -> str:
    """The training split: ``train``; else the only ``*_train`` split; else (RNW's nuScenes layout holds
    ``day_train`` and ``night_train``) ``<prefer>_train``."""
    names = dataset.split_names
    if "train" in names:
        return "train"
    cands = [s for s in names if s.endswith("_train")]
    if len(cands) == 1:
        return cands[0]
    if f"{prefer}_train" in cands:
        return f"{prefer}_train"
    raise NightbenchError(f"no unique training split (splits: {', '.join(names) or 'none'})", dataset.root)


def triplets(dataset: Dataset, split: str = "train") -> list[tuple[Frame, Frame, Frame]]:
    """All (previous, current, next) frame triplets of the split's continuous runs; none crosses a run."""
    out = []
    for run in dataset.train_segments(split):
        out += [(run[i - 1], run[i], run[i + 1]) for i in range(1, len(run) - 1)]
    return out


def draw(seed: int, *keys: int) -> float:
    """A uniform number in [0, 1) fixed by (seed, keys): order- and worker-independent augmentation draws."""
    digest = hashlib.sha256(repr((int(seed),) + tuple(int(k) for k in keys)).encode()).digest()
    return int.from_bytes(digest[:8], "little") / 2 ** 64


def _to_tensor(rgb: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(rgb).permute(2, 0, 1).float().div_(255.0)


class _Frames(TorchDataset):
    def __init__(self, dataset: Dataset, width: int, height: int, flip: bool, seed: int, cache_mb: float = 0,
                 intrinsics: str = RELEASE):
        self.dataset, self.width, self.height = dataset, int(width), int(height)
        self.intrinsics = check_intrinsics_rule(intrinsics)
        self.crop = training_crop(dataset)
        self.flip, self.seed, self.epoch = bool(flip), int(seed), 0
        self.cache_bytes = int(float(cache_mb) * 2 ** 20)
        self.cache: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        if self.width % 32 or self.height % 32 or min(self.width, self.height) < 64:
            raise NightbenchError(f"training resolution {width}x{height} must be a multiple of 32 in both axes "
                                  "and at least 64")

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def _load(self, frame: Frame) -> tuple[np.ndarray, np.ndarray]:
        """(image (H, W, 3) uint8, K) of the prepared frame; from the cache, which fills until ``cache_mb``
        and then keeps what it holds (random access makes eviction no better than keeping)."""
        key = str(frame.image_path)
        hit = self.cache.get(key)
        if hit is not None:
            return hit
        out = prepare_image(read_rgb(frame.image_path), frame.K, self.crop, self.width, self.height,
                            frame.image_path, rule=self.intrinsics)
        if (len(self.cache) + 1) * out[0].nbytes <= self.cache_bytes:
            self.cache[key] = out
        return out


class TripletDataset(_Frames):
    """Item: ``images`` (3, 3, H, W) float in [0, 1] for frames (t-1, t, t+1), ``K`` (3, 3) float32 of the
    network input (principal point by ``intrinsics``: module docstring), ``index``. All three frames share the flip
    draw."""

    def __init__(self, dataset: Dataset, split: str, width: int, height: int, flip: bool = True, seed: int = 0,
                 cache_mb: float = 0, intrinsics: str = RELEASE):
        super().__init__(dataset, width, height, flip, seed, cache_mb, intrinsics)
        self.items = triplets(dataset, split)
        if not self.items:
            raise NightbenchError(f"split '{split}' has no training triplets (runs of at least 3 frames)",
                                  dataset.root)

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, index: int) -> dict:
        loaded = [self._load(f) for f in self.items[index]]
        images = [im for im, _ in loaded]
        K = loaded[1][1]
        if self.flip and draw(self.seed, self.epoch, index) < 0.5:
            images = [im[:, ::-1] for im in images]
            K = flip_intrinsics(K, self.width, self.intrinsics)
        return {"images": torch.stack([_to_tensor(np.ascontiguousarray(im)) for im in images]),
                "K": torch.from_numpy(K).float(), "index": index}


class FrameDataset(_Frames):
    """Single frames (daytime references for PBR). Item: ``image`` (3, H, W) in [0, 1], ``index``."""

    def __init__(self, dataset: Dataset, split: str, width: int, height: int, flip: bool = True, seed: int = 0,
                 cache_mb: float = 0):
        super().__init__(dataset, width, height, flip, seed, cache_mb)
        self.frames = dataset.frames(split)
        if not self.frames:
            raise NightbenchError(f"split '{split}' has no frames", dataset.root)

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, index: int) -> dict:
        return {"image": self.image(index, self.epoch), "index": index}

    def image(self, index: int, epoch: int) -> torch.Tensor:
        """Frame ``index`` (3, H, W) in [0, 1] as epoch ``epoch`` flips it (callable from a prefetch thread)."""
        im, _ = self._load(self.frames[index])
        if self.flip and draw(self.seed + 1, epoch, index) < 0.5:
            im = im[:, ::-1]
        return _to_tensor(np.ascontiguousarray(im))


def epoch_batches(n: int, batch_size: int, epoch: int, seed: int, rank: int = 0, world: int = 1) -> list[list[int]]:
    """This process's batches of one epoch: a seeded permutation of range(n), shared by all processes, cut
    into world * batch_size chunks (incomplete chunks dropped) of which process ``rank`` takes its slice."""
    g = torch.Generator().manual_seed(int(seed) * 100003 + int(epoch))
    perm = torch.randperm(n, generator=g).tolist()
    chunk = batch_size * world
    return [perm[i + rank * batch_size: i + (rank + 1) * batch_size] for i in range(0, n - chunk + 1, chunk)]


def reference_batch(n: int, batch_size: int, step: int, seed: int, rank: int = 0) -> list[int]:
    """Indices of the daytime reference frames for one step (unpaired with the night batch), fixed by
    (seed, step, rank) so a resumed run draws the same."""
    g = torch.Generator().manual_seed(int(seed) * 7919 + int(step) * 31 + int(rank) + 17)
    return torch.randint(0, n, (batch_size,), generator=g).tolist()


def collate(items: list[dict]) -> dict:
    """Stack tensor fields of dataset items into a batch."""
    out = {}
    for k in items[0]:
        v = [it[k] for it in items]
        out[k] = torch.stack(v) if isinstance(v[0], torch.Tensor) else torch.tensor(v)
    return out
