"""The transfer matrix (every test content x every style, at several strengths), the identity test
and MoST's content consistency, computed with the public ``transfer`` function."""
from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from ..bvh import format_bvh, parse_bvh
from ..checkpoint import Checkpoint
from ..judge import Judge, skeleton_height
from ..motion import Motion, world_positions
from ..pipeline import ImplausibleError, StyleStats, style_from_motions, transfer
from . import metrics as M
from .dataset import Clip


def style_vector(stats: StyleStats) -> np.ndarray:
    """``f = concat(mean, std)`` of a latent's per-channel statistics ``(2 C',)``."""
    return np.concatenate([stats.mean, stats.std])


def target_vector(content: StyleStats, style: StyleStats, ck: Checkpoint) -> np.ndarray:
    """The ``f`` a transfer aims at: the style's own statistics (plain AdaIN), or with a style map
    the content's statistics with the style's offset swapped in (``pipeline.target_stats``)."""
    if ck.style_map is None or style.weights is None:
        return style_vector(style)
    return np.concatenate(ck.style_map.target(content.mean, content.std, style.weights))


def clip_stats(clips: list[Clip], ck: Checkpoint) -> list[StyleStats]:
    """Latent statistics of each clip, over the whole clip at the model's frame rate."""
    return [style_from_motions([(c.motion, c.name)], ck) for c in clips]


def choose_style_clips(clips: list[Clip], seed: int = 0) -> dict[tuple[int, str], int]:
    """For every (content index, style): a clip of that style with a different content id, drawn
    with a seeded generator in a fixed order (falling back to any other clip of the style, then
    to the content itself when its style has no other clip)."""
    rng = np.random.default_rng(seed)
    styles = sorted({c.style for c in clips})
    pick = {}
    for i, c in enumerate(clips):
        for s in styles:
            pool = [j for j, d in enumerate(clips) if d.style == s and d.content_id != c.content_id]
            pool = pool or [j for j, d in enumerate(clips) if d.style == s and j != i] or [i]
            pick[(i, s)] = int(pool[rng.integers(len(pool))])
    return pick


@dataclass
class _Content:
    """What is computed once per content clip."""

    clip: Clip
    pos: np.ndarray  # world positions (T, J, 3)
    f: np.ndarray  # style vector of its own latent


def transfer_matrix(clips: list[Clip], stats: list[StyleStats], ck: Checkpoint, judges: list,
                    strengths: tuple[float, ...], seed: int = 0, progress: bool = True,
                    foot_lock: bool = True, desc: str = "transfer matrix") -> list[dict]:
    """One row per (content, target style, strength) with every per-transfer metric and every
    judge's verdict. ``judges``: ``panel.Member`` list; the first one's verdict also fills the
    rows' ``judge_style`` / ``style_hit`` / ``judge_content`` / ``content_hit``. A transfer that
    ``transfer`` refuses (``ImplausibleError``: the user gets no file) is ``refused`` and a miss for
    every judge, for style and for content; its other figures are of the output it refused."""
    pick = choose_style_clips(clips, seed)
    styles = sorted({c.style for c in clips})
    scale = skeleton_height(clips[0].motion.skeleton)
    feet = M.foot_joints(clips[0].motion.skeleton.names)
    top = max(strengths)
    rows = []
    bar = tqdm(total=len(clips) * len(styles) * len(strengths), desc="transfer matrix", unit="transfer",
               disable=not progress, file=sys.stderr)
    bar.set_description(desc)
    for i, clip in enumerate(clips):
        content = _Content(clip, world_positions(clip.motion), style_vector(stats[i]))
        outs, mine = [], []
        for s in styles:
            j = pick[(i, s)]
            for a in strengths:
                out, refused = transfer_or_refusal(clip.motion, stats[j], ck, a, clip.name, foot_lock)
                row = _row(content, out, clips[j], target_vector(stats[i], stats[j], ck), a, ck, feet, scale)
                row["refused"] = refused
                if a == top:
                    row["bvh_roundtrip"] = bvh_roundtrip_ok(out, clip.motion)
                outs.append(out)
                mine.append(row)
                bar.update()
        for k, member in enumerate(judges):
            judge_rows(member, outs, mine, first=k == 0)
        rows += mine
    bar.close()
    return rows


def transfer_or_refusal(motion: Motion, style: StyleStats, ck: Checkpoint, strength: float, name: str,
                        foot_lock: bool) -> tuple[Motion, bool]:
    """The output ``transfer`` gives, and False; or, where it refuses the output as implausible,
    the output it refused (``check=False``) and True."""
    try:
        return transfer(motion, style, ck, strength, name=name, foot_lock=foot_lock), False
    except ImplausibleError:
        return transfer(motion, style, ck, strength, name=name, foot_lock=foot_lock, check=False), True


def _row(content: _Content, out: Motion, style_clip: Clip, f_target: np.ndarray, strength: float,
         ck: Checkpoint, feet: list[int], scale: float) -> dict:
    c = content.clip
    pos = world_positions(out)
    slide_c, slide_o, contact = M.foot_sliding(content.pos, pos, feet, c.motion.fps, scale)
    f_out = style_vector(style_from_motions([(out, c.name)], ck))
    return dict(content=c.name, content_style=c.style, content_label=c.content, target=style_clip.style,
                style_clip=style_clip.name, strength=strength,
                frames_ok=bool(out.n_frames == c.motion.n_frames and out.frame_time == c.motion.frame_time),
                bone_error=M.bone_length_error(out, c.motion, pos, content.pos), quat_error=M.quat_norm_error(out),
                slide_content=slide_c, slide_output=slide_o, contact_share=contact,
                jerk_content=M.jerk(content.pos, c.motion.fps, scale), jerk_output=M.jerk(pos, c.motion.fps, scale),
                style_dist_content=M.style_distance(content.f, f_target),
                style_dist_output=M.style_distance(f_out, f_target))


def judge_rows(member, outs: list[Motion], rows: list[dict], first: bool) -> None:
    """Each row's verdict of one panel member in ``row["panel"][name]``: (style, content, style
    hit, content hit; None where the judge has no content or does not know the content label)."""
    judge = member.judge
    styles, contents = judge.predict(outs)
    for k, row in enumerate(rows):
        known = contents is not None and row["content_label"] in judge.content_names
        kept = not row.get("refused", False)  # a refused transfer wrote nothing: a miss for every judge
        verdict = dict(style=styles[k], content=contents[k] if contents is not None else None,
                       style_hit=kept and styles[k] == row["target"],
                       content_hit=(kept and contents[k] == row["content_label"]) if known else None)
        row.setdefault("panel", {})[member.name] = verdict
        if first:
            row.update(judge_style=verdict["style"], style_hit=verdict["style_hit"],
                       judge_content=verdict["content"], content_hit=verdict["content_hit"])


def bvh_roundtrip_ok(out: Motion, content: Motion) -> bool:
    """The output as written (BVH text, read back) has the content's header, frame count and frame time."""
    back = parse_bvh(format_bvh(out), "<output>")
    src, ref = back.source, content.source
    same_header = not hasattr(ref, "header") or (
        src.header == ref.header and src.frame_time_text == ref.frame_time_text)
    return bool(same_header and back.n_frames == content.n_frames and back.frame_time == content.frame_time)


def copy_baseline(clips: list[Clip], judge: Judge) -> dict:
    """Scores of 'copy the content' (no transfer): each content judged as it is, for every target."""
    styles = sorted({c.style for c in clips})
    pred_s, pred_c = judge.predict([c.motion for c in clips])
    hits = [p == s for p in pred_s for s in styles]
    kept = [p == c.content for p, c in zip(pred_c or [], clips) if c.content in judge.content_names]
    return dict(style_accuracy=float(np.mean(hits)), content_kept=float(np.mean(kept)) if kept else None)


def identity_errors(clips: list[Clip], stats: list[StyleStats], ck: Checkpoint, foot_lock: bool = True) -> np.ndarray:
    """Max world-position error ``(N,)`` of transferring each clip's own style onto itself (strength 1)."""
    return np.array([M.max_position_error(transfer(c.motion, s, ck, 1.0, name=c.name, foot_lock=foot_lock), c.motion)
                     for c, s in zip(clips, stats)])


def content_consistency(clips: list[Clip], stats: list[StyleStats], ck: Checkpoint, fps: float = 60.0,
                        max_frames: int | None = 200, strength: float = 1.0, progress: bool = True,
                        foot_lock: bool = True) -> dict:
    """MoST's content consistency: for every ordered pair (a, b) of clips of the same style, a clip
    with itself included, transfer (content a, style b) and measure, in root-local joint positions,
    the sum over joints of the L2 distance between output and content averaged over frames.

    Reference: Kim et al., "MoST: Motion Style Transformer between Diverse Action Contents",
    CVPR 2024, ``evaluation_CC.py`` (60 fps, the first 200 frames, 21 joints, file units). A
    distance of the model's outputs: those ``transfer`` would refuse as implausible are measured too.
    """
    joints, joint_label = M.joint_subset(clips[0].motion.skeleton.names)
    ref = [M.cc_positions(c.motion, fps, joints, max_frames) for c in clips]
    pairs = [(a, b) for a in range(len(clips)) for b in range(len(clips)) if clips[a].style == clips[b].style]
    same, diff = [], []
    for a, b in tqdm(pairs, desc="content consistency", unit="pair", disable=not progress, file=sys.stderr):
        out = transfer(clips[a].motion, stats[b], ck, strength, name=clips[a].name, foot_lock=foot_lock, check=False)
        d = M.cc_distance(ref[a], M.cc_positions(out, fps, joints, max_frames))
        (same if clips[a].content == clips[b].content else diff).append(d)
    mean = lambda v: float(np.mean(v)) if v else None  # noqa: E731
    return dict(same_content=mean(same), different_content=mean(diff), all=mean(same + diff),
                pairs_same=len(same), pairs_different=len(diff), fps=fps, max_frames=max_frames,
                joints=joint_label, units="file units (sum over joints of mean L2 per frame)",
                strength=strength, scale=skeleton_height(clips[0].motion.skeleton))
