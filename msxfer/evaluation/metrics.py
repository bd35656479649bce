"""Metrics of a transfer, as pure functions of motions and arrays.

Units: positions in the file's units; speeds in file units per second. ``scale`` arguments are the
skeleton's rest height (``motion.skeleton_height``), so thresholds hold for any skeleton size.
"""
from __future__ import annotations

import numpy as np
from sklearn.metrics import calinski_harabasz_score, silhouette_score

from .. import features as feat
from ..footlock.contacts import contact_mask  # the one definition of a foot contact (also M.contact_mask)
from ..motion import Motion, local_positions, world_positions

FOOT_WORDS = ("foot", "toe", "ankle")
# Reference: Aberman et al. 2020 / MoST (Kim et al., CVPR 2024) evaluate on these 21 joints of the
# 31-joint CMU skeleton of the Xia data (the joints with a bone of their own).
MOST_JOINTS = ("Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RightUpLeg", "RightLeg",
               "RightFoot", "RightToeBase", "Spine", "Spine1", "Neck1", "Head", "LeftArm", "LeftForeArm",
               "LeftHand", "LeftHandIndex1", "RightArm", "RightForeArm", "RightHand", "RightHandIndex1")


def separation(f: np.ndarray, labels: list[str] | np.ndarray) -> dict[str, float | None]:
    """Silhouette coefficient and Calinski-Harabasz index of features ``f (N, D)`` by label.

    None where undefined (fewer than 2 labels, or as many labels as samples).
    """
    labels = np.asarray(labels)
    k = len(set(labels.tolist()))
    if k < 2 or k >= len(labels):
        return {"silhouette": None, "calinski_harabasz": None}
    return {"silhouette": float(silhouette_score(f, labels)),
            "calinski_harabasz": float(calinski_harabasz_score(f, labels))}


def max_position_error(a: Motion, b: Motion) -> float:
    """Largest distance between the world positions of any joint in any frame of ``a`` and ``b``."""
    if a.n_frames != b.n_frames:
        return float("inf")
    return float(np.linalg.norm(world_positions(a) - world_positions(b), axis=-1).max(initial=0.0))


def bone_lengths(pos: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """Distance ``(T, J-1)`` between each non-root joint and its parent, from world positions ``(T, J, 3)``."""
    child = np.flatnonzero(parents >= 0)
    return np.linalg.norm(pos[:, child] - pos[:, parents[child]], axis=-1)


def bone_length_error(out: Motion, content: Motion, out_pos: np.ndarray, content_pos: np.ndarray) -> float:
    """Largest change of a bone length, output vs content: of the skeleton's offsets and of the
    joint-to-parent distances in every frame (world positions ``(T, J, 3)`` of both)."""
    if out.n_frames != content.n_frames:
        return float("inf")
    off = np.abs(out.skeleton.bone_lengths() - content.skeleton.bone_lengths()).max(initial=0.0)
    parents = content.skeleton.parents
    fk = np.abs(bone_lengths(out_pos, parents) - bone_lengths(content_pos, parents)).max(initial=0.0)
    return float(max(off, fk))


def quat_norm_error(m: Motion) -> float:
    """Largest deviation of a rotation quaternion's norm from 1."""
    return float(np.abs(np.linalg.norm(m.rotations, axis=-1) - 1.0).max(initial=0.0))


def foot_joints(names: tuple[str, ...] | list[str]) -> list[int]:
    """Indices of the joints whose name says foot, toe or ankle (any case)."""
    return [k for k, n in enumerate(names) if any(w in n.lower() for w in FOOT_WORDS)]


def horizontal_speed(pos: np.ndarray, fps: float) -> np.ndarray:
    """Horizontal (x, z) speed ``(T, F)`` of positions ``pos (T, F, 3)`` (central differences)."""
    if len(pos) < 2:
        return np.zeros(pos.shape[:2])
    return np.linalg.norm(np.gradient(pos[..., [0, 2]], axis=0), axis=-1) * fps


def foot_sliding(content_pos: np.ndarray, output_pos: np.ndarray, feet: list[int], fps: float,
                 scale: float) -> tuple[float, float, float]:
    """Mean horizontal foot speed over the content's contact frames, of the content and of the
    output (world positions ``(T, J, 3)`` at ``fps``), and the share of foot-frames in contact.

    Contact is detected on the content, where the feet are meant to be planted; the output keeps
    the content's root path, so speed the output adds there is sliding the transfer introduced.
    """
    if not feet or len(content_pos) != len(output_pos):
        return float("nan"), float("nan"), 0.0
    pc, po = content_pos[:, feet], output_pos[:, feet]
    mask = contact_mask(pc, fps, scale)
    if not mask.any():
        return float("nan"), float("nan"), 0.0
    return (float(horizontal_speed(pc, fps)[mask].mean()), float(horizontal_speed(po, fps)[mask].mean()),
            float(mask.mean()))


def jerk(pos: np.ndarray, fps: float, scale: float) -> float:
    """Mean magnitude of the third time derivative of joint positions ``pos (T, J, 3)`` at ``fps``,
    in ``scale`` units (body heights) per s^3; NaN under 4 frames. Jitter shows here first: a
    change that kinks every few frames leaves velocity and acceleration nearly alone and multiplies
    this."""
    if len(pos) < 4:
        return float("nan")
    return float(np.linalg.norm(np.diff(pos, n=3, axis=0), axis=-1).mean() * fps ** 3 / scale)


def joint_subset(names: tuple[str, ...], wanted: tuple[str, ...] = MOST_JOINTS) -> tuple[list[int], str]:
    """Indices of ``wanted`` joints when the skeleton has all of them, else all joints; and a label."""
    if all(n in names for n in wanted):
        return [names.index(n) for n in wanted], f"{len(wanted)} joints of MoST/Aberman"
    return list(range(len(names))), f"all {len(names)} joints"


def cc_positions(m: Motion, fps: float, joints: list[int], max_frames: int | None) -> np.ndarray:
    """Root-local joint positions ``(T, len(joints), 3)`` at ``fps``, the first ``max_frames`` frames."""
    p = local_positions(feat.resample(m, fps))[:, joints]
    return p[:max_frames] if max_frames else p


def cc_distance(content: np.ndarray, output: np.ndarray) -> float:
    """Sum over joints of the L2 distance averaged over frames (MoST's content consistency)."""
    n = min(len(content), len(output))
    return float(np.linalg.norm(content[:n] - output[:n], axis=-1).mean(axis=0).sum())


def style_distance(f_a: np.ndarray, f_b: np.ndarray) -> float:
    """Distance between style statistics ``f = concat(mean, std)`` (whole vectors, as the triplet)."""
    return float(np.linalg.norm(np.asarray(f_a) - np.asarray(f_b)))
