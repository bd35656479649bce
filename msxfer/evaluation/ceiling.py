"""The ceiling the invariants leave: what the panel reads of the best output a transfer could make.

A transfer keeps the content's frame times, root path (height included) and heading, and holds the
feet to the content's during its contacts. So the best any transfer could write, given a *real*
clip of the target style performing the content's own action, is that clip's joint rotations
time-aligned onto the content's frames (dynamic time warping of root-local poses), on the content's
root translation and heading, with the content's foot contacts (``msxfer.footlock``): a real
performance of the style, played with the content's timing, path and steps. ``rows`` builds those
outputs for every (content, target style) of the evaluated split for which the split holds another
clip of that style and the content's action, and gives them to the panel as transfer rows at
strength 1 (``model`` = ``NAME``).

Measured on the Xia validation split (``benchmarks/style_ceiling.py``): the judges read 85-96% of
the real style clips as their style, and 49-91% of these oracle outputs, the spectrum judge least:
the rhythm it reads is mostly the content's timing and steps, which the invariants keep. A
transfer's figures are to be read against this row.
"""
from __future__ import annotations

import numpy as np

from .. import features as feat
from .. import rotations as rot
from ..alignment import dtw_match
from ..footlock import lock_feet
from ..judge import clip_features
from ..motion import Motion
from .dataset import Clip
from .transfers import judge_rows

NAME = "ceiling: a real clip of the style on the content's timing, path and steps"
FPS = 30.0  # the alignment's frame rate (the judges')


def oracle(content: Motion, style: Motion) -> Motion:
    """``style``'s joint rotations aligned onto ``content``'s frames, with the content's root
    translations, heading and foot contacts (same skeleton). The content's own clip gives itself."""
    a, b = clip_features(content, FPS, 1), clip_features(style, FPS, 1)
    half = a.shape[1] // 2  # the first half of the judge's columns: the root's and the first joints' positions and speeds
    match, _ = dtw_match(a[:, :half], b[:, :half])  # content's 30 fps frame -> style's 30 fps frame
    t = np.arange(content.n_frames) * content.frame_time
    # 30 fps knots, and the last frames to the last frames (a 120 fps clip ends between two knots)
    knots_c = np.append(np.arange(len(match)) / FPS, t[-1])
    knots_s = np.append(match / FPS, (style.n_frames - 1) * style.frame_time)
    t_style = np.interp(t, knots_c, np.maximum.accumulate(knots_s))
    q = feat.sample_rotations(style.rotations, style.frame_time, np.clip(t_style, 0.0, None))
    parents, tj = content.skeleton.parents, feat.trajectory_joint(content.skeleton)
    q, _ = feat.remove_heading(q, parents, tj)
    _, heading = feat.remove_heading(content.rotations, parents, tj)
    q = rot.normalize(feat.apply_heading(q, parents, tj, heading))
    q[:, feat.ancestors_of(parents, tj)] = content.rotations[:, feat.ancestors_of(parents, tj)]
    out, _ = lock_feet(content.copy(rotations=q), content)
    return out


def pairs(clips: list[Clip]) -> list[tuple[int, str, int]]:
    """``(content index, target style, style clip index)`` for every content and style of which the
    split has another clip with the content's action (the longest: the most of the action to align)."""
    styles = sorted({c.style for c in clips})
    out = []
    for i, c in enumerate(clips):
        for s in styles:
            cands = [j for j, d in enumerate(clips) if d.style == s and d.content == c.content and j != i]
            if c.content and cands:
                out.append((i, s, max(cands, key=lambda j: clips[j].motion.n_frames)))
    return out


def rows(clips: list[Clip], members: list) -> list[dict]:
    """Transfer-matrix rows (strength 1, the panel's verdicts) of the oracle outputs of ``pairs``."""
    todo = pairs(clips)
    if not todo:
        return []
    outs = [oracle(clips[i].motion, clips[j].motion) for i, _, j in todo]
    result = [dict(content=clips[i].name, content_style=clips[i].style, content_label=clips[i].content, target=s,
                   style_clip=clips[j].name, strength=1.0, model=NAME) for i, s, j in todo]
    for member in members:
        judge_rows(member, outs, result, first=False)
    return result
