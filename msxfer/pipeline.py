"""The inference pipeline: a pure function Motion x style -> Motion.

The network runs at the checkpoint's frame rate; what it changes is measured there as a per-joint
rotation ``delta = q_out * q_in^-1`` (``q_in`` being the features the flow encoded, which its
lossless inverse gives back to within 1e-6), smoothed over ``SMOOTH_SECONDS`` and resampled by a
cubic onto the content's own frame times (``msxfer.smoothing``: no jitter), and applied to the
content's own rotations. So the content keeps its frame count, frame rate, detail at 120 fps, root
path, heading and bone lengths, and strength 0 (or the clip's own style) returns it (to 1e-6). Then
the feet are held to the content's during its foot contacts (``msxfer.footlock``). Last, an output
whose body is not plausible against its content is refused (``ImplausibleError``,
``msxfer.rig.plausible``): what is returned is either right or not returned at all.

A file on another humanoid skeleton is mapped onto the checkpoint's in ``prepare`` and the model's
change mapped back onto its own joints in ``finish`` (``msxfer.rig``): everything between sees the
checkpoint's skeleton only. The checkpoint's joints that have no role (fingers), which such a file
cannot give, are read by the model as the rest of its pose predicts them (``rig.fill``), on every
file, the checkpoint's own skeleton included, so a clip reads the same on any skeleton. Channels
that never move in the training data are held at their training values inside the model
(``hold_unseen``), and those joints keep the content's own motion.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from . import exemplars as ex
from . import features as feat
from . import rotations as rot
from .checkpoint import Checkpoint
from .exemplars import Exemplar
from .footlock import LockJob, lock_feet_many
from .model import adain, style_stats
from .motion import Motion, Skeleton
from .rig import Rig, body_joints, checkpoint_rig, role_lock_job, roleless_joints, rest_roles
from .rig.plausible import plausibility_many, problems
from .smoothing import sample_rotations_cubic, smooth_rotations

CHUNK = 256  # model frames per chunk for long clips; results equal one pass (local attention)
BLOCK = 4096  # content frames the change is applied to at a time (memory, not results)


class TransferError(ValueError):
    """A transfer that cannot be done; the message names the file."""


class ImplausibleError(TransferError):
    """A styled output that breaks the body (``rig.plausible``): refused, not written."""


class FootLockWarning(UserWarning):
    """Feet that could not be locked (no legs found by joint name)."""


ALIGNED = "aligned exemplars"  # the target taken from the checkpoint's exemplars aligned to the content
WHOLE_CLIP = "whole-clip statistics"
OOD_SIGMA = 16.0  # normalised units; real Xia test clips reach about 10 (heavy tails)
# a channel that never moved in training (normaliser std floored to 1) is held once the clip's
# value leaves the training value by this much (raw quaternion units; training varied < 1e-4)
HOLD_TOL = 1e-3
MAX_HELD = 0.5  # share of the body's joints that may be held before a clip is refused
# the model's change is smoothed by a Gaussian of this many seconds (one frame at 30 fps), chosen
# on the validation split: jerk 3.6x the content's rather than 10.5x, worst judge's style 28.1% (28.6% unsmoothed),
# contents kept 95.3% (91.4%); two frames cost 1.5 points of style (docs/tried.md, "Smoothing the model's change")
SMOOTH_SECONDS = 1.0 / 30.0


@dataclass
class StyleStats:
    """Latent statistics of a style: per-channel mean and std ``(C',)``, and where they came from."""

    mean: np.ndarray
    std: np.ndarray
    source: str
    weights: np.ndarray | None = None  # its style weights over the style map's styles, if the checkpoint has one
    # the style of the checkpoint's exemplar bank it is (``msxfer.exemplars``), when the bank holds it
    # and the style is named or the style clip reads as it; then a transfer aligns its exemplars
    bank_style: str | None = None
    own: Exemplar | None = None  # the style clip itself, aligned where its action is the content's


def min_frames(ck: Checkpoint) -> int:
    """Shortest clip (in model frames) whose statistics mean anything: a quarter window."""
    return max(2, ck.window // 4)


def check_skeleton(sk: Skeleton, ck: Checkpoint, name: str) -> None:
    """Joint names must be the checkpoint's (bone lengths may differ)."""
    if sk.names == ck.skeleton.names and np.array_equal(sk.parents, ck.skeleton.parents):
        return
    missing = [n for n in ck.skeleton.names if n not in sk.names]
    extra = [n for n in sk.names if n not in ck.skeleton.names]
    detail = []
    if missing:
        detail.append(f"missing joints: {', '.join(missing[:8])}{' ...' if len(missing) > 8 else ''}")
    if extra:
        detail.append(f"unexpected joints: {', '.join(extra[:8])}{' ...' if len(extra) > 8 else ''}")
    if not detail:
        detail.append("same joints in a different hierarchy or order")
    raise TransferError(f"{name}: skeleton does not match the checkpoint's "
                        f"({len(ck.skeleton.names)} joints, root {ck.skeleton.names[0]}): {'; '.join(detail)}")


@dataclass
class Prepared:
    """A content clip ready for the flow (``prepare``): its model-rate features and what ``finish`` needs."""

    content: Motion
    name: str
    x: torch.Tensor  # (C, T) normalised features at the model's fps
    r: torch.Tensor  # (Cr, T) normalised control signal
    heading: np.ndarray  # (T,) the content's heading at the model's fps
    resampled: Motion  # the content at the model's fps
    held: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # joints kept as the content's
    rig: Rig | None = None  # the mapping from the file's own skeleton (``content`` is then on the checkpoint's)
    original: Motion | None = None  # the file's own motion, when mapped
    target: str = ""  # what AdaIN aimed at (``stylize``): ALIGNED or WHOLE_CLIP
    latent: torch.Tensor | None = None  # the content's latent, while an aligned output may yet be refused


def prepare(motion: Motion, ck: Checkpoint, name: str, joint_map: dict[str, str] | None = None) -> Prepared:
    """Map ``motion`` (any humanoid skeleton) onto the checkpoint's skeleton and compute its model-rate
    features (raises TransferError, or ``rig.RigError`` for a skeleton it cannot map)."""
    on_ck, rig = onto_checkpoint(motion, ck, name, joint_map)
    original, motion = (None, motion) if rig is None else (motion, on_ck)
    m = feat.resample(motion, ck.fps)
    if m.n_frames < min_frames(ck):
        raise TransferError(f"{name}: too short: {motion.n_frames} frames ({motion.n_frames * motion.frame_time:.2f} s); "
                            f"the model needs at least {min_frames(ck)} frames at {ck.fps:g} fps "
                            f"({min_frames(ck) / ck.fps:.2f} s)")
    x, r, h = feat.motion_to_features(m, ck.tj)
    dtype = next(ck.model.parameters()).dtype
    xn = ck.x_norm.transform(x)
    if ck.fill is not None:  # the joints no role holds, as the body predicts them (rig.fill)
        xn = ck.fill.apply(xn)
    xn, held = hold_unseen(xn, ck)
    _refuse_if_mostly_held(held, ck, name)
    return Prepared(motion, name, torch.as_tensor(xn, dtype=dtype), torch.as_tensor(ck.r_norm.transform(r), dtype=dtype),
                    h, m, held, rig, original)


def held_joints(item: Prepared, ck: Checkpoint) -> list[str]:
    """The file's joints that keep the content's own motion because the model holds the checkpoint
    joints they read (``item.held``), by the file's own names, in the file's order. The joints with
    no role (fingers) keep theirs always and are not listed (``msxfer skeleton`` calls them unmapped)."""
    if item.rig is None:
        return [ck.skeleton.names[j] for j in item.held]
    held = {int(j) for j in item.held}
    back_from = item.rig.back_reads()
    return [item.original.skeleton.names[f] for f in sorted(back_from) if back_from[f] in held]


def onto_checkpoint(motion: Motion, ck: Checkpoint, name: str = "content", joint_map: dict[str, str] | None = None
                    ) -> tuple[Motion, Rig | None]:
    """``motion`` on the checkpoint's skeleton (itself when it is already there) and the mapping
    used (None then); raises ``rig.RigError`` for a skeleton it cannot map."""
    rig = checkpoint_rig(motion, ck, joint_map, name)
    on_ck = motion if rig is None else rig.onto(motion)
    check_skeleton(on_ck.skeleton, ck, name)
    return on_ck, rig


# what a checkpoint that reads the rest pose says of a rig it holds joints on: the shipped checkpoint
# that reads every file from its joint positions holds none for a rest pose or joint axes alone
POSITIONS_HINT = ("a checkpoint that reads joint positions (--checkpoint xia-any-rig, the default, or one "
                  "trained on `msxfer preprocess`'s default --reading frames) reads any rest pose and joint axes")


def _refuse_if_mostly_held(held: np.ndarray, ck: Checkpoint, name: str) -> None:
    """A clip whose body joints mostly move where the training data never does cannot be styled:
    holding them all would leave little to style, so it is refused rather than written nearly as it
    came in (another model's raw output in ``wild/`` is one)."""
    body = body_joints(ck.skeleton)
    off = [j for j in held if j in body]
    if body and len(off) > MAX_HELD * len(body):
        names = ", ".join(ck.skeleton.names[j] for j in off[:6]) + (" ..." if len(off) > 6 else "")
        raise TransferError(f"{name}: {len(off)} of {len(body)} body joints move where the checkpoint's training "
                            f"data never does ({names}); it cannot style this clip, nothing was written"
                            + (f"; {POSITIONS_HINT}" if ck.motion_frames is None else ""))


def hold_unseen(xn: np.ndarray, ck: Checkpoint) -> tuple[np.ndarray, np.ndarray]:
    """Normalised features ``xn (C, T)`` with what the network has never seen held at the training
    values, and the joints held (their change stays the identity: the content's own motion).

    Held: the channels that never moved in training wherever a joint's clip leaves that value (a
    keyframed hand, a head on another rig), and every channel of a joint that goes further than
    ``OOD_SIGMA`` from the training data (a hand turned about an axis the captured hands never
    use). A clip within the training data (its own skeleton) is not touched, unless the checkpoint
    was trained with the joints that have no role held (``_roleless``): those are held for every clip."""
    const = ck.x_norm.std == 1.0  # Normaliser.fit floors a constant channel's std to exactly 1
    peak = np.abs(xn).max(axis=1, initial=0.0)
    off = (const & (peak > HOLD_TOL)).reshape(-1, 4).any(axis=1)
    far = (peak > OOD_SIGMA).reshape(-1, 4).any(axis=1)
    roleless = _roleless(ck)
    if not (off.any() or far.any() or roleless.any()):
        return xn, np.zeros(0, dtype=np.int64)
    hold = (const & np.repeat(off, 4)) | np.repeat(far | roleless, 4)
    xn = xn.copy()
    xn[hold] = 0.0
    return xn, np.flatnonzero((off & const.reshape(-1, 4).all(axis=1)) | far | roleless)


def _roleless(ck: Checkpoint) -> np.ndarray:
    """``(J,)`` bool: the joints with no role (fingers), held for every clip when the checkpoint was
    trained with them held (``train --hold-roleless``): a file on another skeleton cannot give
    them, so the model must not read them in a file that can."""
    out = np.zeros(ck.skeleton.n_joints, dtype=bool)
    if ck.extra.get("hold_roleless"):
        out[roleless_joints(ck.skeleton)] = True
    return out


def _even(ck: Checkpoint, t: torch.Tensor) -> torch.Tensor:
    """(C, T) as the flow takes it: the squeeze needs an even frame count (the last frame repeated)."""
    return torch.cat([t, t[..., -1:]], -1) if ck.config.temporal == "squeeze" and t.shape[-1] % 2 else t


@torch.no_grad()
def encode_many(ck: Checkpoint, items: list[tuple[torch.Tensor, torch.Tensor]]) -> list[torch.Tensor]:
    """Latents ``(C', T')`` of clips ``(x (C, T), r (Cr, T))``, batched (``MPFN.encode_batch``)."""
    return ck.model.encode_batch([_even(ck, x) for x, _ in items], [_even(ck, r) for _, r in items], CHUNK)


@torch.no_grad()
def decode_many(ck: Checkpoint, items: list[tuple[torch.Tensor, torch.Tensor, int]]) -> list[np.ndarray]:
    """Raw features ``(C, frames)`` of latents ``(z (C', T'), r (Cr, T), frames)``, batched."""
    xs = ck.model.decode_batch([z for z, _, _ in items], [_even(ck, r) for _, r, _ in items], CHUNK)
    return [ck.x_norm.inverse(x[:, :n].double().numpy()) for x, (_, _, n) in zip(xs, items)]


def encode_motion(motion: Motion, ck: Checkpoint, name: str, joint_map: dict[str, str] | None = None) -> torch.Tensor:
    """The latent ``(1, C', T')`` of a whole motion (any humanoid skeleton) at the model's frame rate."""
    p = prepare(motion, ck, name, joint_map)
    return encode_many(ck, [(p.x, p.r)])[0][None]


def style_from_motions(motions: list[tuple[Motion, str]], ck: Checkpoint,
                       joint_map: dict[str, str] | None = None) -> StyleStats:
    """Style statistics pooled over the latents of one or more clips of one style; with an exemplar
    bank, the bank's style the clips read as (``exemplars.KNOWN``), and a single clip kept whole to
    be aligned itself."""
    items = [prepare(motion, ck, name, joint_map) for motion, name in motions]
    zs = [z[None] for z in encode_many(ck, [(p.x, p.r) for p in items])]
    mean, std = style_stats(torch.cat(zs, dim=-1))
    mean, std = mean[0, :, 0].double().numpy(), std[0, :, 0].double().numpy()
    src = motions[0][1] if len(motions) == 1 else f"{len(motions)} clips"
    weights = ck.style_map.weights(mean, std) if ck.style_map is not None else None
    stats = StyleStats(mean, std, src, weights)
    if ck.exemplars is not None and weights is not None and float(weights.max()) >= ex.KNOWN:
        name = ck.style_map.classes[int(np.argmax(weights))]
        if ck.exemplars.of(name):
            stats.bank_style = name
            if len(items) == 1:
                z = zs[0][0].double().numpy()
                stats.own = Exemplar(name, ex.action_of(ck.style_map, z), src, z,
                                     ex.pose_features(items[0].resampled))
    return stats


def style_from_bank(name: str, ck: Checkpoint) -> StyleStats:
    if name not in ck.style_bank:
        raise TransferError(f"unknown style {name!r}; this checkpoint knows: {', '.join(sorted(ck.style_bank))}")
    mean, std = ck.style_bank[name]
    weights = ck.style_map.named(name) if ck.style_map is not None and name in ck.style_map.classes else None
    known = ck.exemplars is not None and bool(ck.exemplars.of(name))
    return StyleStats(np.asarray(mean), np.asarray(std), f"style bank: {name}", weights, name if known else None)


def target_stats(z_c: torch.Tensor, style: StyleStats, ck: Checkpoint) -> tuple[torch.Tensor, torch.Tensor]:
    """The statistics AdaIN gives the content latent ``z_c (1, C', T')``: the style's own (plain
    AdaIN, the paper), or, with a style map, the content's moved by the change of style as it shows
    in the content's own action (``style_offsets.StyleMap.target``)."""
    dtype = z_c.dtype
    if ck.style_map is None or style.weights is None:
        return torch.as_tensor(style.mean, dtype=dtype), torch.as_tensor(style.std, dtype=dtype)
    mean_c, std_c = style_stats(z_c)
    mean, std = ck.style_map.target(mean_c[0, :, 0].double().numpy(), std_c[0, :, 0].double().numpy(), style.weights)
    return torch.as_tensor(mean, dtype=dtype), torch.as_tensor(std, dtype=dtype)


def transfer(content: Motion, style: StyleStats, ck: Checkpoint, strength: float = 1.0,
             name: str = "content", foot_lock: bool = True, joint_map: dict[str, str] | None = None,
             check: bool = True) -> Motion:
    """``content`` with the style ``style`` at ``strength`` (0 = unchanged, 1 = full style).

    ``foot_lock``: during the content's foot contacts, the output's feet move as the content's do
    (``msxfer.footlock``: two-bone IK on the legs), so the transfer adds no foot sliding; a
    skeleton whose legs cannot be found by joint name gets a warning and no lock.

    The three stages, ``prepare`` -> ``stylize`` -> ``finish``, can also be run on many clips at
    once: ``stylize`` batches the flow, and a clip's result does not depend on its batch.
    ``joint_map``: role -> joint name, overriding the roles ``msxfer.rig`` finds. ``check``: refuse
    (``ImplausibleError``) an output whose body is not plausible (``finish``)."""
    item = prepare(content, ck, name, joint_map)
    try:
        return finish(item, stylize([item], style, ck, strength)[0], ck, foot_lock, check)
    except ImplausibleError:
        if item.target != ALIGNED:
            raise
    # past the handler, so that the refused output and its traceback are freed before the second try
    return restyle_whole_clip(item, style, ck, strength, foot_lock)


def restyle_whole_clip(item: Prepared, style: StyleStats, ck: Checkpoint, strength: float,
                       foot_lock: bool = True) -> Motion:
    """``item`` styled again with the whole-clip rule alone, for an output of the aligned exemplars'
    target that was refused as implausible (the exemplar's performance can ask more of the body than
    the content's path and steps allow); ``ImplausibleError`` if that is not plausible either."""
    z_c = item.latent if item.latent is not None else encode_many(ck, [(item.x, item.r)])[0]
    item.latent = None
    z = _whole_clip(z_c, style, ck, strength, style_channel_mask(ck))
    decoded = decode_many(ck, [(z, item.r, item.x.shape[-1])])[0]
    del z_c, z
    item.target = WHOLE_CLIP + " (the aligned exemplars' output was not plausible)"
    return finish(item, decoded, ck, foot_lock, True)


def stylize(items: list[Prepared], style: StyleStats, ck: Checkpoint, strength: float = 1.0
            ) -> list[np.ndarray]:
    """The flow's part, batched: per clip the decoded raw features ``(C, T)`` of the styled latent.

    The change is measured from the features the flow encoded (``_change``), not from a decoding of
    the unchanged latent: the flow is invertible, so that decoding gives them back to within 1e-6
    (float32 rounding), and skipping it saves a third of the flow's cost. At strength 0 the styled
    latent is the content's own, so its decoding is those features: they are returned without
    running the flow, and the output is the content."""
    if not np.isfinite(strength):
        raise TransferError(f"strength must be a number, got {strength}")
    if strength == 0:
        for p in items:
            p.target = WHOLE_CLIP
        return [encoded_features(p, ck) for p in items]
    z_cs = encode_many(ck, [(p.x, p.r) for p in items])
    mask = style_channel_mask(ck)
    zs = []
    for p, z_c in zip(items, z_cs):
        whole = _whole_clip(z_c, style, ck, strength, mask)
        aligned = _aligned(p, z_c, style, ck, strength, mask)
        p.target = WHOLE_CLIP if aligned is None else ALIGNED
        p.latent = None if aligned is None else z_c  # kept for ``restyle_whole_clip``: no second encoding
        zs.append(whole if aligned is None else ex.BLEND * aligned + (1.0 - ex.BLEND) * whole)
    return decode_many(ck, [(z, p.r, p.x.shape[-1]) for z, p in zip(zs, items)])


def _whole_clip(z_c: torch.Tensor, style: StyleStats, ck: Checkpoint, strength: float,
                mask: torch.Tensor | None) -> torch.Tensor:
    """The content latent ``z_c (C', T')`` restyled by AdaIN to whole-clip statistics (``target_stats``)."""
    return adain(z_c[None], *target_stats(z_c[None], style, ck), strength, channels=mask)[0]


def _aligned(item: Prepared, z_c: torch.Tensor, style: StyleStats, ck: Checkpoint, strength: float,
             mask: torch.Tensor | None) -> torch.Tensor | None:
    """The content latent ``z_c (C', T')`` restyled by the checkpoint's exemplars of the style
    aligned to it (``exemplars.restyle``), or None where they cannot (no bank, a style it does not
    hold, no exemplar of the content's action): the whole-clip rule alone then. Where they can, the
    latent is ``exemplars.BLEND`` of this and the rest of the whole-clip rule's (``stylize``)."""
    if ck.exemplars is None or style.bank_style is None:
        return None
    z = ex.restyle(z_c.double().numpy(), ex.pose_features(item.resampled), ck.fps, ck.exemplars,
                   style.bank_style, ck.style_map, strength, style.own)
    if z is None:
        return None
    z = torch.as_tensor(z, dtype=z_c.dtype)
    return z if mask is None else torch.where(mask[:, None], z, z_c)


def encoded_features(item: Prepared, ck: Checkpoint) -> np.ndarray:
    """The raw features ``(C, T)`` the flow encodes for ``item``: held channels at their training values."""
    return ck.x_norm.inverse(item.x.double().numpy())


def finish(item: Prepared, decoded: np.ndarray, ck: Checkpoint, foot_lock: bool = True, check: bool = True) -> Motion:
    """The content with the change from its encoded features to the decoded styled ones applied at
    its own frames, its heading kept, and its feet locked during its contacts; mapped back onto the
    file's own skeleton when ``prepare`` mapped it (``styled``, then ``lock_outputs``).

    ``check``: an output whose body is not plausible against the content (``rig.plausible.LIMITS``:
    the torso tipped over, a leg lifted far past the content's, the body pushed into the floor) raises
    ``ImplausibleError`` instead of being returned, whatever the checkpoint or strength. Off only
    for measuring the model itself."""
    out = styled(item, decoded, ck)
    if foot_lock:
        warn_unlocked(item, lock_outputs([item], [out], ck)[0])
    if check:
        refuse_implausible(item, out)
    return out


def styled(item: Prepared, decoded: np.ndarray, ck: Checkpoint) -> Motion:
    """``finish`` up to the foot lock: the model's change applied to the content at its own frames,
    its heading kept, mapped back onto the file's own skeleton when ``prepare`` mapped it."""
    delta = _change(item, decoded, ck)
    del decoded  # freed here unless the caller keeps it (the decodings of a 10-minute take: 65 MB)
    out = _finish_on_checkpoint(item, delta, ck)
    if item.rig is not None:
        out = item.rig.back(item.original, item.content, out)
    return out


def lock_outputs(items: list[Prepared], outs: list[Motion], ck: Checkpoint,
                 catch: tuple[type[BaseException], ...] = ()) -> list:
    """The foot lock of outputs of ``styled``, in place, a group at once (``footlock.lock_feet_many``:
    a folder's short takes in one pass, each with the bits of its own): on the checkpoint's skeleton
    the knees turn about the hinge of the training data's mean knee rotation; on a mapped file's own
    skeleton the legs are found by role. Returns each output's info (``lock_feet``), or with
    ``catch`` the error of that type that failed it alone."""
    typical = ck.x_norm.mean.reshape(-1, 4)
    jobs = [LockJob(out, item.content, typical) if item.rig is None else role_lock_job(out, item.original, item.rig)
            for item, out in zip(items, outs)]
    return [r if isinstance(r, BaseException) else r[1] for r in lock_feet_many(jobs, in_place=True, catch=catch)]


def warn_unlocked(item: Prepared, info: dict) -> None:
    """A ``FootLockWarning`` when the lock found no leg of a file on the checkpoint's skeleton."""
    if item.rig is None and not info["legs"]:
        warnings.warn(f"{item.name}: feet not locked: {info.get('reason', 'no leg found')}", FootLockWarning,
                      stacklevel=3)


def refuse_implausible(item: Prepared, out: Motion) -> None:
    """Raise ``ImplausibleError`` naming the file and what is wrong when ``out`` (on the file's own
    skeleton) is not a plausible styling of the file (``rig.plausible``)."""
    wrong = implausible_many([item], [out])[0]
    if wrong is not None:
        raise wrong


def implausible_many(items: list[Prepared], outs: list[Motion]) -> list[ImplausibleError | None]:
    """``refuse_implausible`` of many outputs at once, as its error (not raised) or None per output:
    the outputs of one skeleton measured together (``plausibility_many``: a folder's short takes in
    one pass rather than one each)."""
    together: dict[tuple, list[int]] = {}
    sides = []
    for k, item in enumerate(items):
        if item.rig is None:
            content, found = item.content, rest_roles(item.content.skeleton)
            roles, axes = found if found is not None else (None, None)
        else:
            content, roles, axes = item.original, item.rig.roles, item.rig.world_axes
        sides.append((content, roles, axes))
        sk = content.skeleton
        key = (sk.names, sk.parents.tobytes(), None if roles is None else tuple(sorted(roles.joints.items())),
               None if axes is None else tuple(np.asarray(axes.up, dtype=float)))
        together.setdefault(key, []).append(k)
    verdicts: list[ImplausibleError | None] = [None] * len(items)
    for members in together.values():
        _, roles, axes = sides[members[0]]  # one skeleton, roles and up axis; each its own height
        figures = plausibility_many([(sides[k][0], outs[k]) for k in members], roles, axes,
                                    [None if sides[k][2] is None else sides[k][2].height for k in members])
        for k, f in zip(members, figures):
            wrong = problems(f)
            if wrong:
                verdicts[k] = ImplausibleError(
                    f"{items[k].name}: the styled body is not plausible, nothing was written: "
                    f"{'; '.join(wrong)}. Try a lower --strength or another style clip")
    return verdicts


def _change(item: Prepared, decoded: np.ndarray, ck: Checkpoint) -> np.ndarray:
    """The model's change ``delta = q_out * q_in^-1 (T', J, 4)`` at its own frame rate, from the
    features the flow encoded (held channels at their training values, as the flow saw them) to the
    decoded styled ones, smoothed over ``SMOOTH_SECONDS`` (``smoothing``: the network's frame-to-frame
    wobble is jitter, not style); identity on the held joints and on the trajectory joint's ancestors."""
    parents = item.content.skeleton.parents
    q_out = _decoded_rotations(decoded, parents, ck.tj, item.heading)
    q_in = _decoded_rotations(encoded_features(item, ck), parents, ck.tj, item.heading)
    delta = smooth_rotations(rot.multiply(q_out, rot.conjugate(q_in)), SMOOTH_SECONDS / item.resampled.frame_time)
    delta[:, item.held] = np.array([1.0, 0.0, 0.0, 0.0])  # held joints keep the content's own motion
    # the trajectory joint's ancestors carry placement, not style: they stay the content's
    delta[:, feat.ancestors_of(parents, ck.tj)] = np.array([1.0, 0.0, 0.0, 0.0])
    return delta


def _finish_on_checkpoint(item: Prepared, delta: np.ndarray, ck: Checkpoint) -> Motion:
    """The content on the checkpoint's skeleton with the change ``delta`` applied at its own frames
    (``_apply_change``, in blocks of frames)."""
    content, name, m = item.content, item.name, item.resampled
    parents = content.skeleton.parents
    rotations = np.empty_like(content.rotations)
    for a in range(0, content.n_frames, BLOCK):  # in blocks of frames: a 10-minute take needs no GBs
        b = min(content.n_frames, a + BLOCK)
        rotations[a:b] = _apply_change(delta, m.frame_time, content.rotations[a:b],
                                       np.arange(a, b) * content.frame_time, parents, ck.tj)
    if not np.all(np.isfinite(rotations)):
        raise TransferError(f"{name}: the model produced non-finite rotations; nothing was written")
    if item.rig is not None:  # a step on the way back to the file (``Rig.back`` reads its rotations alone)
        return replace(content, rotations=rotations)
    return content.copy(rotations=rotations)


def _apply_change(delta: np.ndarray, model_frame_time: float, q: np.ndarray, times: np.ndarray,
                  parents: np.ndarray, tj: int) -> np.ndarray:
    """The content's rotations ``q (N, J, 4)`` at ``times (N,)`` with the change ``delta (T', J, 4)``
    (at the model's frame rate) interpolated there and applied, and the heading kept exactly."""
    delta_c = sample_rotations_cubic(delta, model_frame_time, times)  # C1: no kink at the model's frames
    if feat.ancestors_of(parents, tj):  # the trajectory joint's delta is in the world frame (its ancestors are folded into it)
        p = feat._ancestors_world(q, parents, tj)
        delta_c[:, tj] = rot.multiply(rot.conjugate(p), rot.multiply(delta_c[:, tj], p))
    return _keep_heading(rot.normalize(rot.multiply(delta_c, q)), q, parents, tj)


def style_channel_mask(ck: Checkpoint) -> torch.Tensor | None:
    """The latent channels AdaIN acts on (a checkpoint trained with a style/content split), or None."""
    n = int(ck.extra.get("style_channels", 0) or 0)
    if not n:
        return None
    mask = torch.zeros(ck.config.flow_channels, dtype=torch.bool)
    mask[:n] = True
    return mask


def _decoded_rotations(x: np.ndarray, parents: np.ndarray, tj: int, h: np.ndarray) -> np.ndarray:
    """Rotations from decoded features with any yaw the network put on the trajectory joint
    removed, then the content's heading ``h`` put back (the heading is the content's, always).
    The ancestors are folded into the trajectory joint, as in the features."""
    q = rot.normalize(np.ascontiguousarray(x.T).reshape(x.shape[1], -1, 4))
    q[:, feat.ancestors_of(parents, tj)] = np.array([1.0, 0.0, 0.0, 0.0])
    q, _ = feat.remove_heading(q, parents, tj)
    return feat.apply_heading(q, parents, tj, h)


def _keep_heading(q: np.ndarray, q_content: np.ndarray, parents: np.ndarray, tj: int) -> np.ndarray:
    """``q (T, J, 4)`` with the trajectory joint's heading replaced by the content's own, exactly:
    composing two heading-free rotations (the delta and the content's pose) can still turn it."""
    q, _ = feat.remove_heading(q, parents, tj)
    _, h = feat.remove_heading(q_content, parents, tj)
    return feat.apply_heading(q, parents, tj, h)
