"""Checkpoints: one self-describing file that ``torch.load(..., weights_only=True)`` reads.

It carries everything a transfer needs: format name and version, msxfer version, model and
training configs, weights, normaliser statistics, the skeleton, fps and window, the trajectory
joint, style names with a style bank (latent mean/std per named style), the style offsets (when the
model was trained for them), the fill of the joints without a role for files from other skeletons
(``rig.fill``), the exemplar bank (``msxfer.exemplars``: latents of real clips of each style that
a transfer aligns to its content), step and data fingerprint.
"""
from __future__ import annotations

import importlib.util
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from . import __version__
from .data import skeleton_from_dict, skeleton_to_dict
from .exemplars import ExemplarBank
from .features import Normaliser
from .fileio import atomic_path
from .model import FlowConfig, MPFN
from .motion import Skeleton
from .rig.fill import RoleFill
from .rig.motion_frames import frames_from_payload, frames_to_payload
from .style_offsets import StyleMap

FORMAT = "msxfer-checkpoint"
VERSION = 1
DEFAULT_NAME = "xia-any-rig"
ENV_VAR = "MSXFER_CHECKPOINT"  # a checkpoint file to use instead of the shipped default


def shipped_dir() -> Path:
    """The folder of the checkpoints shipped with msxfer: the package ``msxfer.shipped`` (the
    repository's ``checkpoints/``, mapped by setup.cfg), for an editable and a regular install alike.
    A source tree used without any install falls back to its ``checkpoints/`` folder."""
    try:
        spec = importlib.util.find_spec("msxfer.shipped")
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.submodule_search_locations:
        return Path(list(spec.submodule_search_locations)[0])
    return Path(__file__).resolve().parent.parent / "checkpoints"


def shipped_checkpoints() -> dict[str, Path]:
    """Shipped checkpoints by name (file stem), e.g. ``{"xia": .../xia.pt, ...}``."""
    folder = shipped_dir()
    return {p.stem: p for p in sorted(folder.glob("*.pt"))} if folder.is_dir() else {}


DEFAULT_CHECKPOINT = shipped_dir() / f"{DEFAULT_NAME}.pt"


def resolve_checkpoint(spec: str | Path | None = None) -> Path:
    """The checkpoint file meant by ``spec``: a path; or the name of a shipped checkpoint
    (``xia-unseen-strutting``); or, with no spec, ``$MSXFER_CHECKPOINT``, else the shipped default.
    Raises ``CheckpointError`` saying where it looked and what to do."""
    if spec is None or str(spec) == "":
        env = os.environ.get(ENV_VAR)
        if env:
            path = Path(env).expanduser()
            if not path.is_file():
                raise CheckpointError(f"{path}: checkpoint not found (set by {ENV_VAR}; point it at a checkpoint "
                                      f"file, or unset it to use the shipped default)")
            return path
        spec = DEFAULT_NAME
    path = Path(spec).expanduser()
    if path.is_file():
        return path
    shipped = shipped_checkpoints()
    name = path.name[:-3] if path.name.endswith(".pt") else path.name
    if len(path.parts) == 1 and name in shipped:
        return shipped[name]
    known = ", ".join(shipped) or "none"
    raise CheckpointError(f"{path}: checkpoint not found; looked for that file and for a shipped checkpoint of that "
                          f"name in {shipped_dir()} (shipped: {known}). Give --checkpoint a checkpoint file or a "
                          f"shipped name, or set {ENV_VAR}; if the shipped ones are missing, reinstall msxfer")


class CheckpointError(ValueError):
    """A checkpoint that cannot be used; the message names the file."""


@dataclass
class Checkpoint:
    """A loaded model with everything needed to use it."""

    model: MPFN
    config: FlowConfig
    x_norm: Normaliser
    r_norm: Normaliser
    skeleton: Skeleton
    fps: float
    window: int
    tj: int
    style_names: list[str]
    style_bank: dict[str, tuple[np.ndarray, np.ndarray]]  # name -> (mean (C',), std (C',))
    train_config: dict = field(default_factory=dict)
    step: int = 0
    fingerprint: str = ""
    extra: dict = field(default_factory=dict)
    path: str = ""
    style_map: StyleMap | None = None  # style offsets (msxfer preset); None: plain AdaIN (the paper)
    fill: RoleFill | None = None  # the roleless joints' channels, predicted from the body for every file (``rig.fill``)
    # joint -> (2, 4): its bone frame read from the training clips' joint positions (``rig.motion_frames``);
    # None in a checkpoint trained on rotations as the files had them
    motion_frames: dict[int, np.ndarray] | None = None
    exemplars: ExemplarBank | None = None  # real clips' latents for aligned targets (``msxfer exemplars``)


def to_payload(ck: Checkpoint) -> dict:
    """The plain dict that is saved (tensors, numbers, strings, lists, dicts only)."""
    state = {k: v.detach().cpu().clone() for k, v in ck.model.state_dict().items()}
    bank = {n: {"mean": torch.as_tensor(m, dtype=torch.float32), "std": torch.as_tensor(s, dtype=torch.float32)}
            for n, (m, s) in ck.style_bank.items()}
    return {
        "format": FORMAT, "version": VERSION, "msxfer_version": __version__,
        "model_config": ck.config.to_dict(), "train_config": ck.train_config, "state_dict": state,
        "x_norm": ck.x_norm.to_dict(), "r_norm": ck.r_norm.to_dict(),
        "skeleton": skeleton_to_dict(ck.skeleton), "fps": float(ck.fps), "window": int(ck.window),
        "trajectory_joint": int(ck.tj), "style_names": list(ck.style_names), "style_bank": bank,
        "step": int(ck.step), "data_fingerprint": ck.fingerprint, "extra": ck.extra,
        "style_map": ck.style_map.to_payload() if ck.style_map is not None else None,
        "fill": ck.fill.to_payload() if ck.fill is not None else None,
        "motion_frames": frames_to_payload(ck.motion_frames),
        "exemplars": ck.exemplars.to_payload() if ck.exemplars is not None else None,
    }


def save_checkpoint(ck: Checkpoint, path: str | Path) -> None:
    """Save atomically; refuses weights that are not finite."""
    for name, t in ck.model.state_dict().items():
        if t.is_floating_point() and not torch.isfinite(t).all():
            raise CheckpointError(f"{path}: refusing to save non-finite weights ({name})")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        torch.save(to_payload(ck), tmp)


def load_checkpoint(path: str | Path | None = None, device: str = "cpu") -> Checkpoint:
    """Load a checkpoint: a file, a shipped checkpoint's name, or by default ``$MSXFER_CHECKPOINT``
    or the shipped ``xia`` (``resolve_checkpoint``)."""
    path = resolve_checkpoint(path)
    try:
        p = torch.load(path, map_location=device, weights_only=True)
    except Exception as e:  # torch raises many types for a file that is not a checkpoint
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(e).__name__})") from None
    if not isinstance(p, dict) or p.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not an msxfer checkpoint")
    if p.get("version") != VERSION:
        raise CheckpointError(f"{path}: checkpoint format version {p.get('version')} is not supported "
                              f"(this msxfer {__version__} reads version {VERSION})")
    return from_payload(p, str(path))


def from_payload(p: dict, path: str = "") -> Checkpoint:
    cfg = FlowConfig.from_dict(p["model_config"])
    model = MPFN(cfg)
    try:
        model.load_state_dict(p["state_dict"])
    except RuntimeError as e:
        raise CheckpointError(f"{path}: weights do not match the model config ({str(e)[:200]})") from None
    model.eval()
    bank = {n: (v["mean"].double().numpy(), v["std"].double().numpy()) for n, v in p["style_bank"].items()}
    try:
        style_map = StyleMap.from_payload(p["style_map"]) if p.get("style_map") else None
    except (KeyError, TypeError, ValueError):
        raise CheckpointError(f"{path}: its style offsets are not in the form this msxfer reads") from None
    try:
        fill = RoleFill.from_payload(p["fill"]) if p.get("fill") else None
    except (KeyError, TypeError, ValueError, AttributeError):
        raise CheckpointError(f"{path}: its fill of the roleless joints is not in the form this msxfer reads") from None
    try:
        frames = frames_from_payload(p.get("motion_frames"))
    except (KeyError, TypeError, ValueError):
        raise CheckpointError(f"{path}: its motion frames are not in the form this msxfer reads") from None
    try:
        exemplars = ExemplarBank.from_payload(p.get("exemplars"))
    except (KeyError, TypeError, ValueError, AttributeError):
        raise CheckpointError(f"{path}: its exemplar bank is not in the form this msxfer reads") from None
    return Checkpoint(model, cfg, Normaliser.from_dict(p["x_norm"]), Normaliser.from_dict(p["r_norm"]),
                      skeleton_from_dict(p["skeleton"]), p["fps"], p["window"], p["trajectory_joint"],
                      list(p["style_names"]), bank, p.get("train_config", {}), p.get("step", 0),
                      p.get("data_fingerprint", ""), p.get("extra", {}), path,
                      style_map, fill, frames, exemplars)
