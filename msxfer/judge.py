"""An independent judge of style and content: small temporal conv nets trained on real clips only.

The judge scores what a transfer produced without looking through the model's eyes: its input is
not the flow's latent but the motion itself, as root-local joint positions (root x/z removed,
facing +Z, height kept; ``motion.local_positions``) divided by the skeleton's height, and their
velocities, at 30 fps, in 32-frame windows (stride 8; a clip shorter than a window is played back
and forth, as ``data.pad_reflect`` does). Two separate classifiers, one for style and one for
content, each a few 1D convolutions over time with a global average pool; a clip's prediction is
the mean of its windows' logits.

It is trained on the TRAINING split's real clips (never on model output), with a fixed seed, and
cached as a plain versioned dict (``torch.save``) whose fingerprint covers the training files,
their labels and the judge's configuration, and nothing of the checkpoint: the same judge can
score any model trained on that data. A stale cache is retrained; an unwritable one is kept in
memory.
"""
from __future__ import annotations

import hashlib
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torch import nn

from . import features as feat
from .data import DataError, Labelled, pad_reflect, windows
from .motion import Motion, Skeleton, local_positions, skeleton_height  # noqa: F401 (skeleton_height: also here)
from .cache import cache_file, load_or_build
from .fileio import atomic_path

FORMAT = "msxfer-judge"
VERSION = 2  # 2: only the joints with a bone of their own
_STD_FLOOR = 1e-6


class JudgeError(DataError):
    """A judge that cannot be built or used (no training clips, a different skeleton, ...)."""


@dataclass(frozen=True)
class JudgeConfig:
    """Representation, network and training settings; all of them enter the cache fingerprint."""

    fps: float = 30.0
    window: int = 32
    stride: int = 8
    width: int = 64
    dropout: float = 0.3
    epochs: int = 80
    batch: int = 64
    lr: float = 2e-3
    weight_decay: float = 1e-3
    noise: float = 0.05  # std of Gaussian noise on the normalised input, training only
    seed: int = 0


def judge_joints(skeleton: Skeleton) -> list[int]:
    """The root and every joint with a bone of its own: a zero offset puts a joint exactly on its
    parent (11 of Xia's 31 joints), a copy that only costs the first convolution time."""
    return [0] + [j for j in range(1, skeleton.n_joints) if np.linalg.norm(skeleton.offsets[j]) > 1e-9]


def clip_features(motion: Motion, fps: float = 30.0, min_frames: int = 32) -> np.ndarray:
    """Judge input of a clip: ``(T, 6J')`` root-local positions / height of the ``judge_joints``
    and their velocities (heights per second), at ``fps``; clips shorter than ``min_frames`` are
    ping-pong padded."""
    m = feat.resample(motion, fps)
    if m.n_frames < min_frames:
        m = pad_reflect(m, min_frames)
    joints = judge_joints(motion.skeleton)
    pos = local_positions(m)[:, joints] / skeleton_height(motion.skeleton)  # (T, J', 3)
    vel = np.diff(pos, axis=0, prepend=pos[:1]) * fps
    return np.concatenate([pos, vel], axis=-1).reshape(m.n_frames, -1).astype(np.float32)


def clip_windows(x: np.ndarray, window: int, stride: int) -> np.ndarray:
    """Windows ``(N, C, W)`` of clip features ``x (T, C)`` (the last window flush with the end)."""
    starts = windows(len(x), window, stride)
    return np.stack([x[s:s + window].T for s in starts])


class ConvClassifier(nn.Module):
    """A few 1D convolutions over time, a global average pool and a linear layer: ``(B, C, W) -> (B, K)``."""

    def __init__(self, channels: int, classes: int, width: int = 64, dropout: float = 0.3):
        super().__init__()
        def block(c_in, c_out, k, stride=1):
            return [nn.Conv1d(c_in, c_out, k, stride=stride, padding=k // 2), nn.BatchNorm1d(c_out),
                    nn.ReLU(), nn.Dropout(dropout)]
        self.body = nn.Sequential(*block(channels, width, 5), *block(width, width, 5, 2),
                                  *block(width, width, 3))
        self.head = nn.Linear(width, classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.body(x).mean(dim=-1))  # (B, K)


@dataclass
class Judge:
    """Style and content classifiers with their input normaliser; ``content_net`` is None when the
    training clips carry no content labels."""

    config: JudgeConfig
    joint_names: tuple[str, ...]
    style_names: list[str]
    content_names: list[str]
    mean: np.ndarray  # (C,)
    std: np.ndarray  # (C,)
    style_net: ConvClassifier
    content_net: ConvClassifier | None
    fingerprint: str
    info: dict = field(default_factory=dict)  # training clips, windows, seconds

    def logits(self, motions: list[Motion]) -> tuple[np.ndarray, np.ndarray | None]:
        """Clip logits ``(N, styles)`` and ``(N, contents)`` (None without a content net)."""
        if not motions:
            return np.zeros((0, len(self.style_names))), (np.zeros((0, len(self.content_names)))
                                                          if self.content_net else None)
        wins, owner = [], []
        for k, m in enumerate(motions):
            if m.skeleton.names != self.joint_names:
                raise JudgeError("the judge was trained on another skeleton "
                                 f"({len(self.joint_names)} joints, root {self.joint_names[0]})")
            w = clip_windows(clip_features(m, self.config.fps, self.config.window),
                             self.config.window, self.config.stride)
            wins.append(w)
            owner += [k] * len(w)
        x = torch.from_numpy((np.concatenate(wins) - self.mean[:, None]) / self.std[:, None]).float()
        owner = torch.as_tensor(owner)
        return (_clip_mean(self.style_net, x, owner, len(motions)),
                _clip_mean(self.content_net, x, owner, len(motions)) if self.content_net else None)

    def predict(self, motions: list[Motion]) -> tuple[list[str], list[str] | None]:
        """Predicted style names and content names (None without a content net) of ``motions``."""
        s, c = self.logits(motions)
        styles = [self.style_names[i] for i in s.argmax(1)]
        return styles, ([self.content_names[i] for i in c.argmax(1)] if c is not None else None)

    def to_payload(self) -> dict:
        return {"format": FORMAT, "version": VERSION, "fingerprint": self.fingerprint,
                "config": asdict(self.config), "joint_names": list(self.joint_names),
                "style_names": self.style_names, "content_names": self.content_names,
                "mean": torch.from_numpy(self.mean), "std": torch.from_numpy(self.std),
                "style_state": self.style_net.state_dict(),
                "content_state": self.content_net.state_dict() if self.content_net else None,
                "info": self.info}

    @classmethod
    def from_payload(cls, p: dict) -> "Judge":
        cfg = JudgeConfig(**p["config"])
        channels = len(p["mean"])
        style_net = _net(channels, len(p["style_names"]), cfg, p["style_state"])
        content_net = _net(channels, len(p["content_names"]), cfg, p["content_state"]) if p["content_state"] else None
        return cls(cfg, tuple(p["joint_names"]), list(p["style_names"]), list(p["content_names"]),
                   p["mean"].numpy(), p["std"].numpy(), style_net, content_net, p["fingerprint"], p["info"])


@torch.no_grad()
def _clip_mean(net: nn.Module, x: torch.Tensor, owner: torch.Tensor, n: int, batch: int = 512) -> np.ndarray:
    net.eval()
    logits = torch.cat([net(x[i:i + batch]) for i in range(0, len(x), batch)])
    total = torch.zeros(n, logits.shape[1]).index_add_(0, owner, logits)
    return (total / torch.bincount(owner, minlength=n).clamp(min=1)[:, None]).numpy()


def _net(channels: int, classes: int, cfg: JudgeConfig, state: dict | None = None) -> ConvClassifier:
    net = ConvClassifier(channels, classes, cfg.width, cfg.dropout)
    if state is not None:
        net.load_state_dict(state)
    net.eval()
    return net


def fingerprint(items: list[Labelled], config: JudgeConfig) -> str:
    """Hash of the judge's format, configuration and training files (names, sizes, labels)."""
    h = hashlib.sha256(f"{FORMAT}:{VERSION}:{sorted(asdict(config).items())}".encode())
    for it in sorted(items, key=lambda it: it.path.name):
        size = it.path.stat().st_size if it.path.exists() else -1
        h.update(f"{it.path.name}:{it.style}:{it.content}:{size}\n".encode())
    return h.hexdigest()[:16]


def training_labels(items: list[Labelled], who: str) -> tuple[list[str], list[str]]:
    """The style and content names a judge learns from ``items`` (sorted); raises JudgeError for fewer
    than 2 styles."""
    styles = sorted({it.style for it in items})
    if len(styles) < 2:
        raise JudgeError(f"{who} needs training clips of at least 2 styles (found {len(styles)})")
    return styles, sorted({it.content for it in items if it.content})


def train_judge(items: list[Labelled], motions: list[Motion], config: JudgeConfig = JudgeConfig(),
                log: Callable[[str], None] | None = None) -> Judge:
    """Train the style and content classifiers on ``motions`` (real training clips) labelled by ``items``."""
    t0 = time.perf_counter()
    styles, contents = training_labels(items, "the judge")
    seqs = [clip_features(m, config.fps, config.window) for m in motions]
    allx = np.concatenate(seqs)
    mean, std = allx.mean(0), allx.std(0)
    std = np.where(std < _STD_FLOOR, 1.0, std).astype(np.float32)
    seqs = [(s - mean) / std for s in seqs]
    with torch.random.fork_rng():
        torch.manual_seed(config.seed)
        style_net = _fit(seqs, [styles.index(it.style) for it in items], len(styles), config, "style", log)
        content_net = None
        if len(contents) >= 2:
            labels = [contents.index(it.content) if it.content else -1 for it in items]
            content_net = _fit(seqs, labels, len(contents), config, "content", log)
    info = dict(clips=len(items), frames=int(len(allx)), seconds=round(time.perf_counter() - t0, 1))
    return Judge(config, motions[0].skeleton.names, styles, contents, mean.astype(np.float32), std,
                 style_net, content_net, fingerprint(items, config), info)


def _fit(seqs: list[np.ndarray], labels: list[int], classes: int, cfg: JudgeConfig, what: str,
         log: Callable[[str], None] | None) -> ConvClassifier:
    """Train one classifier on random 32-frame crops of the labelled sequences (label -1: unused)."""
    keep = [k for k, y in enumerate(labels) if y >= 0]
    x = torch.from_numpy(np.concatenate([seqs[k] for k in keep]))  # (frames, C)
    starts, y, first = [], [], 0
    for k in keep:
        n = len(seqs[k])
        starts.append(torch.arange(first, first + n - cfg.window + 1))
        y.append(torch.full((n - cfg.window + 1,), labels[k]))
        first += n
    starts, y = torch.cat(starts), torch.cat(y)
    # Classes are weighted by their share of crops (walks are most of Xia's frames).
    weight = len(y) / (classes * torch.bincount(y, minlength=classes).clamp(min=1).float())
    net = ConvClassifier(x.shape[1], classes, cfg.width, cfg.dropout)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    per_epoch = max(cfg.batch, len(starts) // cfg.stride)
    steps = cfg.epochs * (per_epoch // cfg.batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, cfg.lr, total_steps=max(steps, 1))
    offsets = torch.arange(cfg.window)
    loss_fn = nn.CrossEntropyLoss(weight=weight)
    net.train()
    for step in range(steps):
        pick = torch.randint(len(starts), (cfg.batch,))
        xb = x[starts[pick, None] + offsets].transpose(1, 2)  # (B, C, W)
        xb = xb + cfg.noise * torch.randn_like(xb)
        loss = loss_fn(net(xb), y[pick])
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        if log and (step + 1) % max(1, steps // 5) == 0:
            log(f"judge {what}: step {step + 1}/{steps}, loss {loss.item():.3f}")
    net.eval()
    return net


def judge_path(checkpoint_path: str | Path, items: list[Labelled] | None = None,
               config: JudgeConfig = JudgeConfig()) -> Path:
    """Where the judge of a checkpoint is cached: in the user's cache directory (``msxfer.cache``),
    never beside the checkpoint. With the training ``items`` (and ``config``), one file per training
    set (its ``fingerprint``): evaluating on two datasets in turn does not retrain each time, and a
    copy of a folder finds the judge of the original."""
    if items is None:
        return cache_file("judges", checkpoint_path)
    return cache_file("judges", checkpoint_path, key=f"{Path(checkpoint_path).resolve()}|{fingerprint(items, config)}")


def load_cached(path: Path, expected: str) -> Judge | None:
    """The judge cached at ``path`` if it is readable, of this format and version, and fingerprint."""
    if not path.is_file():
        return None
    try:
        p = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:  # a truncated or foreign file is simply stale
        return None
    if not isinstance(p, dict) or p.get("format") != FORMAT or p.get("version") != VERSION:
        return None
    if p.get("fingerprint") != expected:
        return None
    try:
        return Judge.from_payload(p)
    except (KeyError, TypeError, RuntimeError):
        return None


def save_judge(judge: Judge, path: Path) -> None:
    """Write atomically (a temporary file in the same folder, then a rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        torch.save(judge.to_payload(), tmp)


def load_or_train(path: Path | None, items: list[Labelled], motions: Callable[[], list[Motion]],
                  config: JudgeConfig = JudgeConfig(),
                  log: Callable[[str], None] | None = None) -> tuple[Judge, str]:
    """The cached judge when its fingerprint matches, else a newly trained one (saved when possible).

    ``motions`` is called only when training is needed. Returns the judge and what happened:
    ``"reused"``, ``"trained"`` or ``"trained (not cached: ...)"``.
    """
    log = log or _stderr
    expected = fingerprint(items, config)

    def build() -> Judge:
        log(f"judge: training on {len(items)} real training clips (seed {config.seed})")
        return train_judge(items, motions(), config, log)

    return load_or_build(path, lambda p: load_cached(p, expected), build, save_judge, log, "judge")


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)
