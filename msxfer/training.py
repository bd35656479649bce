"""The training loop: single process, or distributed data parallel under ``torchrun``.

A run directory holds ``config.json`` (resolved), ``log.jsonl`` (one line per logged step, every
loss term), ``last.pt`` (resumable: weights, optimiser, RNG states) and ``model.pt`` (the
self-describing checkpoint that ``transfer`` reads).
"""
from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist

from .checkpoint import Checkpoint, save_checkpoint
from .rig.motion_frames import frames_from_payload
from .data import TRAIN, ClipDataset
from .model import FlowConfig, MPFN
from .model.adain import style_stats
from .model.critic import Critic, critic_accuracy, train_critic
from .model.losses import SEPARATIONS, LossWeights, band_energy, motion_stat_vector, mpfn_losses
from .fileio import atomic_path
from .style_offsets import fit_action_offsets, fit_style_map, pool_by_file, stat_vector


class TrainError(RuntimeError):
    """Training cannot go on (bad options, or the loss stayed non-finite)."""


@dataclass
class TrainConfig:
    steps: int = 3000
    batch: int = 32
    lr: float = 5e-4
    seed: int = 0
    device: str = "auto"
    log_every: int = 10
    save_every: int = 250
    grad_clip: float = 1.0
    max_bad_steps: int = 20
    style_channels: int = 0  # latent channels that carry style (AdaIN acts there only); 0 = all
    critic_steps: int = 600
    style_target: str = "clip"  # AdaIN target in training: the style clip's statistics, or "offset"
    offset_every: int = 100  # steps between refits of the style offsets (style_target "offset")
    strength_mix: float = 0.0  # share of each batch transferred at a random strength in [0, 1] (the rest at 1)
    # the joints with no role (fingers) read at their training mean by the model, in training and in
    # every transfer (``pipeline.hold_unseen``): no file on another skeleton can give them
    hold_roleless: bool = False
    weights: LossWeights = field(default_factory=LossWeights)

    @property
    def uses_critic(self) -> bool:
        w = self.weights
        return bool(w.critic_style or w.critic_content or w.keep)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["weights"] = self.weights.to_dict()
        return d


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise TrainError("--device cuda: no CUDA device is available (use --device cpu)")
    if name not in ("cpu", "cuda"):
        raise TrainError(f"--device {name!r}: expected auto, cpu or cuda")
    return torch.device(name)


class TripletSampler:
    """Draws anchor / same-style positive / other-style clips from the training split."""

    def __init__(self, ds: ClipDataset, rng: np.random.Generator):
        self.idx = np.flatnonzero(ds.split == TRAIN)
        self.style = ds.style[self.idx]
        self.by_style = {s: self.idx[self.style == s] for s in np.unique(self.style)}
        if len(self.by_style) < 2:
            raise TrainError("training needs at least two styles in the training split")
        self.rng = rng

    def draw(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a = self.rng.choice(self.idx, n)
        styles = list(self.by_style)
        pos = np.array([self.rng.choice(self.by_style[s]) for s in self._style_of(a)])
        neg = []
        for s in self._style_of(a):
            other = self.rng.choice([t for t in styles if t != s])
            neg.append(self.rng.choice(self.by_style[other]))
        return a, pos, np.array(neg)

    def _style_of(self, ids: np.ndarray) -> np.ndarray:
        return self.style[np.searchsorted(self.idx, ids)]


def build_model(ds: ClipDataset, overrides: dict | None = None) -> MPFN:
    cfg = FlowConfig(channels=ds.x.shape[1], cond_channels=ds.r.shape[1],
                     band=2 * int(ds.meta["window"]), **(overrides or {}))
    return MPFN(cfg)


class Trainer:
    """Trains an MPFN on a ClipDataset; knows the model only through its forward/inverse."""

    def __init__(self, ds: ClipDataset, run_dir: Path, cfg: TrainConfig, model_overrides: dict | None = None,
                 progress: bool = True):
        self.ds, self.run_dir, self.cfg, self.progress = ds, Path(run_dir), cfg, progress
        self.rank, self.world = _dist_info()
        self.device = resolve_device(cfg.device)
        if self.world > 1 and self.device.type == "cuda":
            self.device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
        torch.manual_seed(cfg.seed)
        self.rng = np.random.default_rng(cfg.seed + 1000 * self.rank)
        self.model = build_model(ds, model_overrides).to(self.device)
        self.model_overrides = model_overrides or {}
        self.opt = torch.optim.Adam(self.model.parameters(), lr=cfg.lr)
        self.sampler = TripletSampler(ds, self.rng)
        if cfg.hold_roleless:
            hold_roleless(ds)
        x = ds.x_norm.transform(ds.x).astype(np.float32)
        r = ds.r_norm.transform(ds.r).astype(np.float32)
        self.x, self.r = torch.from_numpy(x), torch.from_numpy(r)
        self.mean = torch.tensor(ds.x_norm.mean, dtype=torch.float32, device=self.device)
        self.std = torch.tensor(ds.x_norm.std, dtype=torch.float32, device=self.device)
        self.step = 0
        self.mask = style_mask(self.model.cfg, cfg.style_channels, self.device)
        self.critic = None
        if cfg.style_target not in ("clip", "offset"):
            raise TrainError(f"style target {cfg.style_target!r}: expected clip or offset")
        if not 0.0 <= cfg.strength_mix <= 1.0:
            raise TrainError(f"strength mix {cfg.strength_mix}: expected a share between 0 and 1")
        if cfg.weights.separation not in SEPARATIONS:
            raise TrainError(f"separation {cfg.weights.separation!r}: expected one of {', '.join(SEPARATIONS)}")
        self.offsets: torch.Tensor | None = None  # (styles, actions + 1, 2C'), refitted every offset_every steps
        # (styles, actions + 1, 4C): style offsets of the input's motion statistics, fitted once
        self.motion_offsets = self._motion_offsets(motion_stat_vector) if cfg.weights.motion else None
        # (styles, actions + 1, C * bands): the same for the input's band energies (``band_energy``)
        self.rhythm_offsets = self._motion_offsets(band_energy) if cfg.weights.rhythm else None

    # -- state ------------------------------------------------------------------------------
    def resume(self) -> None:
        state = torch.load(self.run_dir / "last.pt", map_location=self.device, weights_only=False)
        self.model.load_state_dict(state["model"])
        self.opt.load_state_dict(state["opt"])
        self.step = state["step"]
        torch.set_rng_state(state["torch_rng"])
        self.rng.bit_generator.state = state["np_rng"]
        if state.get("offsets") is not None:  # the offsets in use, so that resuming is exact
            self.offsets = state["offsets"].to(self.device)

    def _save_last(self) -> None:
        state = dict(model=self.model.state_dict(), opt=self.opt.state_dict(), step=self.step,
                     torch_rng=torch.get_rng_state(), np_rng=self.rng.bit_generator.state,
                     config=self.cfg.to_dict(), offsets=self.offsets)
        with atomic_path(self.run_dir / "last.pt") as tmp:
            torch.save(state, tmp)

    # -- loop -------------------------------------------------------------------------------
    def batch(self) -> dict[str, torch.Tensor]:
        a, p, n = self.sampler.draw(self.cfg.batch)
        pick = lambda t, i: t[torch.from_numpy(i)].to(self.device)  # noqa: E731
        labels = lambda v, i: torch.from_numpy(v[i]).long().to(self.device)  # noqa: E731
        b = dict(x=pick(self.x, a), r=pick(self.r, a), x_pos=pick(self.x, p), r_pos=pick(self.r, p),
                 x_sty=pick(self.x, n), r_sty=pick(self.r, n), style=labels(self.ds.style, a),
                 style_sty=labels(self.ds.style, n), content=labels(self.ds.content, a))
        if self.cfg.strength_mix > 0:  # a dial that works: intermediate strengths are trained too
            alpha = np.ones(self.cfg.batch, dtype=np.float32)
            mixed = int(round(self.cfg.strength_mix * self.cfg.batch))
            alpha[:mixed] = self.rng.uniform(0.0, 1.0, mixed)
            b["strength"] = torch.from_numpy(alpha).to(self.device)
        if self.offsets is not None:
            # the change of style as it shows in the anchor's action (label -1: the last slot, additive)
            b["delta"] = self.offsets[b["style_sty"], b["content"]] - self.offsets[b["style"], b["content"]]
        if self.motion_offsets is not None:
            mo = self.motion_offsets
            b["delta_motion"] = mo[b["style_sty"], b["content"]] - mo[b["style"], b["content"]]
        if self.rhythm_offsets is not None:
            ro = self.rhythm_offsets
            b["delta_rhythm"] = ro[b["style_sty"], b["content"]] - ro[b["style"], b["content"]]
        return b

    def _motion_offsets(self, vector) -> torch.Tensor:
        """Per-action style offsets of the training clips' ``vector`` (``motion_stat_vector``,
        ``band_energy``) of their input features."""
        train = self.ds.split == TRAIN
        x = self.x[torch.from_numpy(train)]
        f = torch.cat([vector(x[i:i + 256]) for i in range(0, len(x), 256)]).double().numpy()
        O = fit_action_offsets(f, self.ds.style[train], self.ds.content[train], len(self.ds.style_names),
                               len(self.ds.content_names))
        return torch.as_tensor(O, dtype=torch.float32, device=self.device)

    def refit_offsets(self) -> None:
        """Style offsets of the current latent, by least squares over all training clips."""
        train = self.ds.split == TRAIN
        mean, std = encode_stats(self.model, self.ds, train)
        O = fit_action_offsets(stat_vector(mean, std), self.ds.style[train], self.ds.content[train],
                               len(self.ds.style_names), len(self.ds.content_names))
        self.offsets = torch.as_tensor(O, dtype=torch.float32, device=self.device)

    def prepare_critic(self) -> None:
        """Train the frozen critic on real training clips once (saved in the run directory)."""
        path = self.run_dir / "critic.pt"
        train = torch.from_numpy(self.ds.split == TRAIN)
        n_s, n_c = len(self.ds.style_names), len(self.ds.content_names)
        if path.exists():
            self.critic = Critic(self.x.shape[1], n_s, n_c)
            self.critic.load_state_dict(torch.load(path, weights_only=True))
            self.critic.eval().requires_grad_(False)
        else:
            style, content = torch.from_numpy(self.ds.style).long(), torch.from_numpy(self.ds.content).long()
            self.critic = train_critic(self.x[train], style[train], content[train], n_s, n_c,
                                       steps=self.cfg.critic_steps, seed=self.cfg.seed)
            if self.rank == 0:
                torch.save(self.critic.state_dict(), path)
            test = ~train
            acc = critic_accuracy(self.critic, self.x[test], style[test], content[test]) if test.any() else None
            if self.rank == 0 and acc:
                print(f"critic: style {acc[0]:.0%}, content {acc[1]:.0%} on the held-out clips", file=sys.stderr)
        self.critic.to(self.device)

    def initialise(self) -> None:
        """Data-dependent ActNorm init on the first batch (saved with the weights, never redone)."""
        b = self.batch()
        with torch.no_grad():
            self.model.initialise(b["x"], b["r"])

    def train(self) -> dict:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if self.step == 0:
            self.initialise()
        if self.cfg.uses_critic:
            self.prepare_critic()
        if self.world > 1:  # every rank starts from rank 0's weights (ActNorm init included)
            for t in self.model.state_dict().values():
                dist.broadcast(t, src=0)
        net = self.model
        log = open(self.run_dir / "log.jsonl", "a", encoding="utf-8") if self.rank == 0 else None
        bar = _progress(self.cfg.steps, self.step, self.progress and self.rank == 0)
        bad, t0, last = 0, time.time(), {}
        try:
            while self.step < self.cfg.steps:
                terms = self._one_step(net)
                if terms is None:
                    bad += 1
                    if bad > self.cfg.max_bad_steps:
                        if self.rank == 0:  # skipped steps never stepped: these are the last good weights
                            self._save_last()
                        raise TrainError(f"loss non-finite for {bad} consecutive steps at step {self.step}; "
                                         f"stopped (last good weights are in {self.run_dir / 'last.pt'})")
                    continue
                bad = 0
                self.step += 1
                last = terms
                bar.update(1)
                bar.set_postfix({k: f"{v:.3g}" for k, v in terms.items()}, refresh=False)
                if log and (self.step % self.cfg.log_every == 0 or self.step == self.cfg.steps):
                    log.write(json.dumps(dict(step=self.step, time=round(time.time() - t0, 2), **terms)) + "\n")
                    log.flush()
                if self.rank == 0 and self.step % self.cfg.save_every == 0:
                    self._save_last()
        finally:
            bar.close()
            if log:
                log.close()
        if self.rank == 0:
            self._save_last()
        return last

    def _one_step(self, net) -> dict | None:
        if self.cfg.style_target == "offset" and (self.offsets is None or self.step % self.cfg.offset_every == 0):
            self.refit_offsets()
        self.model.train()
        b = self.batch()
        terms = mpfn_losses(net, b, self.mean, self.std, self.cfg.weights, self.critic, self.mask)
        total = terms["total"]
        if self.world > 1:  # every rank must agree to skip, or DDP's all-reduce would hang
            flag = torch.tensor([float(torch.isfinite(total))], device=self.device)
            dist.all_reduce(flag, op=dist.ReduceOp.MIN)
            finite = bool(flag.item())
        else:
            finite = bool(torch.isfinite(total))
        if not finite:
            self.opt.zero_grad(set_to_none=True)
            return None
        self.opt.zero_grad(set_to_none=True)
        total.backward()
        if self.world > 1:
            _average_gradients(self.model, self.world)
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.grad_clip)
        self.opt.step()
        if not all(torch.isfinite(p).all() for p in self.model.parameters()):
            raise TrainError(f"weights became non-finite at step {self.step}; nothing was saved")
        return {k: float(v.detach()) for k, v in terms.items()}

    # -- export -----------------------------------------------------------------------------
    def checkpoint(self) -> Checkpoint:
        return make_checkpoint(self.model, self.ds, self.cfg.to_dict(), self.step, self.cfg.style_channels,
                               self.cfg.style_target == "offset")


def style_mask(cfg: FlowConfig, style_channels: int, device=None) -> torch.Tensor | None:
    """Boolean mask ``(C',)`` of the latent channels AdaIN acts on: the first ``style_channels``
    (the 1x1 convolutions are free to rotate style into them); None for all channels."""
    if not style_channels:
        return None
    if not 0 < style_channels <= cfg.flow_channels:
        raise TrainError(f"--style-channels {style_channels}: must be between 1 and {cfg.flow_channels}")
    mask = torch.zeros(cfg.flow_channels, dtype=torch.bool, device=device)
    mask[:style_channels] = True
    return mask


def hold_roleless(ds: ClipDataset) -> None:
    """Set the dataset's channels of the joints that have no role (``rig.roleless_joints``) to the
    training mean, in place: the model then never reads them (their normalised value is 0)."""
    from .rig import roleless_joints

    joints = roleless_joints(ds.skeleton)
    if len(joints):
        ch = (4 * joints[:, None] + np.arange(4)).ravel()
        ds.x[:, ch] = np.asarray(ds.x_norm.mean)[ch][None, :, None]


def make_checkpoint(model: MPFN, ds: ClipDataset, train_config: dict, step: int,
                    style_channels: int = 0, offsets: bool = False) -> Checkpoint:
    """A Checkpoint with a style bank: per style, the mean over its training clips of the latent
    per-channel mean and std; with ``offsets`` also the fitted ``StyleMap`` that transfers use."""
    model.eval()
    train = ds.split == TRAIN
    fill = None  # the roleless joints, as every transfer reads them: predicted from the body (rig.fill)
    if not train_config.get("hold_roleless", False):
        from .rig import roleless_joints
        from .rig.fill import fit_fill

        fill = fit_fill(ds.x_norm.transform(ds.x[train]), roleless_joints(ds.skeleton), np.asarray(ds.x_norm.std) == 1.0)
    mean, std = encode_stats(model, ds, train, fill=fill)  # the clips' statistics as a transfer computes them
    bank = style_bank(mean, std, ds.style[train], ds.style_names)
    style_map = None
    if offsets:  # fitted on whole-file statistics, like those a transfer computes
        fm, fs, first = pool_by_file(mean, std, ds.clip_file[train])
        style_map = fit_style_map(fm, fs, ds.style[train][first], ds.content[train][first], list(ds.style_names),
                                  list(ds.content_names))
    return Checkpoint(model, model.cfg, ds.x_norm, ds.r_norm, ds.skeleton, float(ds.meta["fps"]),
                      int(ds.meta["window"]), int(ds.meta["tj"]), list(ds.style_names), bank,
                      train_config, step, ds.meta.get("fingerprint", ""),
                      {"holdout_styles": ds.meta.get("holdout_styles", []),
                       "holdout_contents": ds.meta.get("holdout_contents", []), "style_channels": int(style_channels),
                       "hold_roleless": bool(train_config.get("hold_roleless", False))},
                      style_map=style_map, fill=fill, motion_frames=frames_from_payload(ds.meta.get("motion_frames")))


@torch.no_grad()
def encode_stats(model: MPFN, ds: ClipDataset, mask: np.ndarray, batch: int = 256,
                 fill=None) -> tuple[np.ndarray, np.ndarray]:
    """Latent per-channel mean and std ``(N, C')`` of the clips selected by ``mask``; with ``fill``
    (``rig.fill.RoleFill``) their roleless joints read as it predicts them, as ``pipeline.prepare`` does."""
    dev = next(model.parameters()).device
    xn = ds.x_norm.transform(ds.x[mask])
    if fill is not None:
        xn = np.stack([fill.apply(c) for c in xn]) if len(xn) else xn
    x = torch.from_numpy(xn.astype(np.float32))
    r = torch.from_numpy(ds.r_norm.transform(ds.r[mask]).astype(np.float32))
    means, stds = [], []
    for i in range(0, len(x), batch):
        m, s = style_stats(model(x[i:i + batch].to(dev), r[i:i + batch].to(dev)))
        means.append(m[..., 0].cpu().double().numpy())
        stds.append(s[..., 0].cpu().double().numpy())
    if not means:
        return np.zeros((0, 0)), np.zeros((0, 0))
    return np.concatenate(means), np.concatenate(stds)


def style_bank(mean: np.ndarray, std: np.ndarray, styles: np.ndarray,
               names: list[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per named style, the mean over its clips of the latent per-channel mean and std ``(N, C')``."""
    return {name: (mean[styles == k].mean(0), std[styles == k].mean(0))
            for k, name in enumerate(names) if (styles == k).any()}


def run_training(dataset: Path, run_dir: Path, cfg: TrainConfig, model_overrides: dict | None = None,
                 resume: bool = False, progress: bool = True) -> dict:
    """Train and write ``run_dir/model.pt``; returns a summary (steps, seconds, last loss terms)."""
    _maybe_init_dist()
    run_dir = Path(run_dir)
    if not resume and (run_dir / "last.pt").exists():
        raise TrainError(f"{run_dir}: already holds a run; use --resume to continue it or another -o")
    if resume and not (run_dir / "last.pt").exists():
        raise TrainError(f"{run_dir}: nothing to resume (no last.pt)")
    ds = ClipDataset.load(dataset)
    run_dir.mkdir(parents=True, exist_ok=True)
    if resume:
        saved = json.loads((run_dir / "config.json").read_text())
        model_overrides = saved.get("model_overrides", {})
    trainer = Trainer(ds, run_dir, cfg, model_overrides, progress)
    if resume:
        trainer.resume()
    if trainer.rank == 0:
        (run_dir / "config.json").write_text(json.dumps(dict(
            train=cfg.to_dict(), model=trainer.model.cfg.to_dict(), model_overrides=trainer.model_overrides,
            dataset=str(dataset), data_fingerprint=ds.meta.get("fingerprint"), world_size=trainer.world), indent=2))
    t0 = time.time()
    last = trainer.train()
    seconds = time.time() - t0
    if trainer.rank == 0:
        save_checkpoint(trainer.checkpoint(), run_dir / "model.pt")
    if trainer.world > 1:
        dist.barrier()
        dist.destroy_process_group()
    if trainer.rank != 0:  # one result, from the process that wrote the checkpoint
        return None
    return dict(steps=trainer.step, seconds=round(seconds, 1), loss=last, run_dir=str(run_dir),
                checkpoint=str(run_dir / "model.pt"))


def _average_gradients(model: torch.nn.Module, world: int) -> None:
    """Data parallelism by hand: the losses call the flow's inverse as well as its forward, which
    DistributedDataParallel's forward-only hooks do not see, so gradients are averaged here."""
    for p in model.parameters():
        if p.grad is None:
            p.grad = torch.zeros_like(p)
        dist.all_reduce(p.grad)
        p.grad /= world


def _dist_info() -> tuple[int, int]:
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def _maybe_init_dist() -> None:
    if int(os.environ.get("WORLD_SIZE", "1")) > 1 and not dist.is_initialized():
        backend = "nccl" if torch.cuda.is_available() else "gloo"
        dist.init_process_group(backend)


def _progress(total: int, initial: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, disable=not enabled, file=sys.stderr, unit="step",
                dynamic_ncols=True, mininterval=1.0)


__all__ = ["TrainConfig", "Trainer", "run_training", "make_checkpoint", "TrainError"]
