"""Aligned exemplars: AdaIN's target taken, frame by frame, from real performances of the style.

Whole-clip statistics of a style say how a style moves on average; they cannot say how an old man
lifts his knee at the top of a step. The evaluation's ceiling row (``evaluation.ceiling``) shows how
much more there is: a real clip of the target style in the content's action, time-warped onto the
content, reads far more as the style than any whole-clip rule. So the checkpoint carries an
*exemplar bank*: the latents of some of its training clips, each with its style, its action and
its root-local poses (``pose_features``). A transfer then

1. estimates the content's action (the style map's action estimator on its latent statistics);
2. aligns the bank's exemplars of the target style and that action (the ``PRESELECT`` of nearest
   mean pose, and a style clip of that action) to the content by dynamic time warping of root-local
   poses (``alignment.dtw_best``) and keeps the ``TOP`` of least cost;
3. takes, at each content frame, the moving mean and std (a Gaussian of ``SIGMA`` latent frames) of
   those exemplars' latents at the frames aligned with it, averaged over them: a target per frame;
4. moves the content's latent from its own moving statistics to that target (``local_adain``),
   blended by strength; the latent written is ``BLEND`` of that and the rest of the whole-clip
   rule's (``pipeline.stylize``): the whole-clip offsets keep the content's own action where the
   exemplar's performance of it differs.

A content longer than 1.5 ``SEGMENT_SECONDS`` is aligned in overlapping stretches, each with its
own action estimate and subsequence alignment, cross-faded. Where the bank holds no exemplar of the
content's action in the target style, the transfer keeps the whole-clip rule. The bank records its
files (``ExemplarBank.files``): a judge trained on a clip recognises that clip, so ``evaluate``
trains its judges without them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .alignment import dtw_best, moving_stats, sample_at, smooth_path
from .motion import Motion, local_positions, skeleton_height
from .style_offsets import StyleMap, stat_vector

SIGMA = 1.0  # latent frames (the latent runs at twice the model's 30 fps: a window of about 0.07 s)
TOP = 1  # exemplars blended per stretch (validation: the single best-aligned reads best)
SEGMENT_SECONDS = 4.0  # a content longer than 1.5 times this is aligned in stretches of this length
MIN_FRAMES = 8  # exemplars shorter than this (latent frames) are not kept
MATCH_SIGMA = 1.5  # pose frames the alignment is smoothed over
BLEND = 0.7  # of the aligned target; the rest the whole-clip rule's (validation: 5 points more content for 1.5 of style)
PRESELECT = 8  # exemplars aligned per stretch: those whose mean pose is nearest the stretch's
KNOWN = 0.5  # a style clip is taken for a style of the bank when the style map gives it this much
FORMAT = "msxfer-exemplars"
VERSION = 1


def pose_features(motion: Motion) -> np.ndarray:
    """``(T, 3J')`` root-local positions / height of the joints with a bone of their own (and the
    root): what alignment compares, frame by frame, at the motion's own frame rate."""
    sk = motion.skeleton
    joints = [0] + [j for j in range(1, sk.n_joints) if np.linalg.norm(sk.offsets[j]) > 1e-9]
    pos = local_positions(motion)[:, joints] / skeleton_height(sk)
    return pos.reshape(motion.n_frames, -1).astype(np.float32)


@dataclass
class Exemplar:
    """One performance: its style and action, its file, its latent ``z (C', T)`` and its poses
    ``poses (T, D)`` at the model's frame rate."""

    style: str
    action: str
    file: str
    z: np.ndarray
    poses: np.ndarray


@dataclass
class ExemplarBank:
    exemplars: list[Exemplar]

    @property
    def files(self) -> list[str]:
        return sorted({e.file for e in self.exemplars})

    @property
    def styles(self) -> list[str]:
        return sorted({e.style for e in self.exemplars})

    def of(self, style: str, action: str | None = None) -> list[Exemplar]:
        return [e for e in self.exemplars if e.style == style and (action is None or e.action == action)]

    def to_payload(self) -> dict:
        """Latents and poses as float16 tensors (a checkpoint keeps tensors, lists and strings only)."""
        return {"format": FORMAT, "version": VERSION,
                "style": [e.style for e in self.exemplars], "action": [e.action for e in self.exemplars],
                "file": [e.file for e in self.exemplars],
                "z": [torch.as_tensor(e.z, dtype=torch.float16) for e in self.exemplars],
                "poses": [torch.as_tensor(e.poses, dtype=torch.float16) for e in self.exemplars]}

    @classmethod
    def from_payload(cls, p: dict | None) -> "ExemplarBank | None":
        if p is None:
            return None
        if p.get("format") != FORMAT or p.get("version") != VERSION:
            raise ValueError("exemplar bank of another format")
        ex = [Exemplar(s, a, f, z.float().numpy(), q.float().numpy())
              for s, a, f, z, q in zip(p["style"], p["action"], p["file"], p["z"], p["poses"])]
        if any(e.z.ndim != 2 or e.poses.ndim != 2 or not len(e.poses) or e.z.shape[1] < len(e.poses)
               or not np.all(np.isfinite(e.z)) for e in ex):
            raise ValueError("exemplar latents and poses disagree")
        return cls(ex)

    def nbytes(self) -> int:
        return sum(2 * (e.z.size + e.poses.size) for e in self.exemplars)


def split_files(items: list, seed: int = 0) -> tuple[list, list]:
    """The bank's half and the rest of labelled training ``items`` (``data.Labelled``): in each
    (style, action) cell, sorted by file name, every other file from a seeded start goes to the bank,
    so each cell gives the bank half its files (the odd one to the bank) and the judges the other half."""
    cells: dict = {}
    for it in items:
        cells.setdefault((it.style, it.content), []).append(it)
    rng = np.random.default_rng(seed)
    bank, rest = [], []
    for key in sorted(cells):
        files = sorted(cells[key], key=lambda it: it.path.name)
        start = int(rng.integers(2))
        for k, it in enumerate(files):
            (bank if (k + start) % 2 == 0 else rest).append(it)
    return bank, rest


def target_frames(z_c: np.ndarray, poses_c: np.ndarray, exemplars: list[Exemplar], top: int = TOP,
                  sigma: float = SIGMA, open_ends: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The per-frame target ``(mean, std)``, each ``(C', T)``, for a content of latent
    ``z_c (C', T)`` and poses ``poses_c (T, D)``: the ``top`` exemplars of least alignment cost,
    each's moving statistics at the frames aligned with the content's, averaged."""
    t = z_c.shape[1]
    means, stds = [], []
    for k, match, _ in dtw_best(poses_c, [e.poses for e in exemplars], open_ends, top):
        e = exemplars[k]
        m, s = moving_stats(e.z, sigma)
        at = _latent_match(match, t, len(poses_c), e.z.shape[1], len(e.poses))
        means.append(sample_at(m, at))
        stds.append(sample_at(s, at))
    return np.mean(means, axis=0), np.exp(np.mean(np.log(stds), axis=0))


def _latent_match(match: np.ndarray, t_c: int, n_c: int, t_e: int, n_e: int) -> np.ndarray:
    """A pose-frame alignment ``match (n_c,)`` (content pose frame -> exemplar pose frame) as one of
    latent frames: for each of the content's ``t_c`` latent frames the exemplar's latent frame
    (the latent may run at a multiple of the poses' rate)."""
    match = smooth_path(match, MATCH_SIGMA)  # no staircase: a held frame, then a jump, is jerk
    u = np.arange(t_c) * (n_c / t_c)  # content latent frame -> content pose frame (the last ones past the last pose)
    ends = np.append(match, 2 * match[-1] - match[-2] if n_c > 1 else match[-1])  # one step on, at the match's pace
    return np.interp(u, np.arange(n_c + 1), ends) * (t_e / n_e)


CHANNELS = 32  # latent channels ``local_adain`` takes at a time: each is its own, and a long take needs no copies


def local_adain(z_c: np.ndarray, mean_t: np.ndarray, std_t: np.ndarray, strength: float,
                sigma: float = SIGMA, out: np.ndarray | None = None) -> np.ndarray:
    """``z_c (C', T)`` moved from its own moving statistics to the per-frame target, blended by
    ``strength`` (0: ``z_c`` exactly), ``CHANNELS`` channels at a time (the same bits as all at once);
    into ``out`` when given (it may be ``mean_t`` or ``std_t``, read channel by channel first)."""
    if out is None:
        out = np.empty(z_c.shape, dtype=np.result_type(z_c, mean_t, std_t))
    for c in range(0, z_c.shape[0], CHANNELS):
        cs = slice(c, c + CHANNELS)
        mean_c, std_c = moving_stats(z_c[cs], sigma)
        styled = std_t[cs] * (z_c[cs] - mean_c) / std_c + mean_t[cs]
        out[cs] = strength * styled + (1.0 - strength) * z_c[cs]
    return out


def stretches(t: int, segment: int) -> list[tuple[int, int]]:
    """``[start, end)`` of the overlapping stretches a content of ``t`` latent frames is aligned in:
    the whole of it up to 1.5 ``segment``, else stretches of ``segment`` frames, half overlapping."""
    if t <= 1.5 * segment:
        return [(0, t)]
    hop = segment // 2
    starts = list(range(0, t - segment, hop)) + [t - segment]
    return [(s, s + segment) for s in starts]


def crossfade(t: int, spans: list[tuple[int, int]]) -> list[np.ndarray]:
    """Per stretch its weights ``(end - start,)``: a Hann-like ramp in the overlaps, summing to one."""
    raw = []
    for a, b in spans:
        n = b - a
        w = np.minimum(np.arange(1, n + 1), np.arange(n, 0, -1)).astype(np.float64)
        raw.append(np.minimum(w / max(1, n // 4), 1.0))
        if a == 0:
            raw[-1][: n // 2] = 1.0
        if b == t:
            raw[-1][n // 2:] = 1.0
    total = np.zeros(t)
    for (a, b), w in zip(spans, raw):
        total[a:b] += w
    return [w / total[a:b] for (a, b), w in zip(spans, raw)]


def action_of(style_map: StyleMap | None, z: np.ndarray) -> str | None:
    """The action the style map's estimator reads in latent ``z (C', T)`` (None without one)."""
    if style_map is None or not style_map.actions:
        return None
    mean = z.mean(axis=1)
    std = np.sqrt(z.var(axis=1) + 1e-5)
    return style_map.actions[int(np.argmax(style_map.action_probabilities(stat_vector(mean, std))))]


def nearest(exemplars: list[Exemplar], poses: np.ndarray, n: int = PRESELECT) -> list[Exemplar]:
    """The ``n`` exemplars whose mean pose is nearest ``poses (T, D)``'s: what is worth aligning."""
    if len(exemplars) <= n:
        return list(exemplars)
    centre = poses.mean(axis=0)
    d = [float(np.sum((e.poses.mean(axis=0) - centre) ** 2)) for e in exemplars]
    return [exemplars[k] for k in np.argsort(d, kind="stable")[:n]]


def restyle(z_c: np.ndarray, poses_c: np.ndarray, fps: float, bank: ExemplarBank, style: str,
            style_map: StyleMap | None, strength: float, own: Exemplar | None = None, top: int = TOP,
            sigma: float = SIGMA) -> np.ndarray | None:
    """The content's latent ``z_c (C', T)``, with poses ``poses_c (N, D)`` at ``fps`` a second (the
    model's rate), restyled toward the bank's exemplars of ``style`` aligned to it, at ``strength``; ``own`` (the user's style clip) competes with them by how well it aligns where its
    action is the whole content's (so a clip given as its own style clip aligns to itself exactly, in
    every stretch, and comes back as it is); validation: letting it compete whatever its action lost
    1.8 points of contents.
    None when some stretch has no exemplar of its action in that style: the caller keeps the
    whole-clip rule for the whole clip."""
    z_c = np.asarray(z_c, dtype=np.float64)  # float64: a re-expressed file lands on the native one to 1e-6, not 2e-5
    t, n = z_c.shape[1], len(poses_c)
    spans = stretches(t, max(2, int(round(SEGMENT_SECONDS * fps * t / n))))
    whole = action_of(style_map, z_c) if own is not None else None  # the style clip's action against the content's
    mean_t, log_std_t = np.zeros_like(z_c), np.zeros_like(z_c)
    for (a, b), w in zip(spans, crossfade(t, spans)):
        zs = z_c[:, a:b]
        pa, pb = int(np.floor(a * n / t)), max(int(np.ceil(b * n / t)), int(np.floor(a * n / t)) + 1)
        ps = poses_c[pa:pb]
        action = action_of(style_map, zs)
        cands = nearest(bank.of(style, action), ps)
        if own is not None and (whole is None or own.action == whole):
            cands.append(own)  # it competes with the bank's by how well it aligns
        if not cands:
            return None
        m, s = target_frames(zs, ps, cands, top, sigma, open_ends=len(spans) > 1)
        mean_t[:, a:b] += w * m
        log_std_t[:, a:b] += w * np.log(s)
    np.exp(log_std_t, out=log_std_t)
    return local_adain(z_c, mean_t, log_std_t, strength, sigma, out=mean_t)
