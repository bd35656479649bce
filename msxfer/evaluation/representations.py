"""What the panel's judges see of a motion: three window representations, each a plain array.

Every representation cuts a clip into the conv judge's windows (30 fps, 32 frames, stride 8; a clip
shorter than a window is played back and forth, ``data.pad_reflect``) and describes each window by
one vector. They are built to disagree in what they can notice, so that a transfer has to change
the motion itself to convince all of them, and none of them is the flow's latent:

- ``pose``: mean and std over the window of root-local joint positions / body height and of their
  velocities (where the body is and how fast it moves: posture, amplitude, speed);
- ``rotation``: mean and std of each joint's local rotation as a rotation vector (root heading
  removed) and of its angular speed (how each joint bends and how quickly it turns, blind to bone
  lengths and to where the hands end up);
- ``spectrum``: log energy of root-local joint positions / height and of their velocities in six
  frequency bands of the window, each channel's mean over the window removed (rhythm, bounce,
  jerkiness and tremor, blind to posture).
"""
from __future__ import annotations

import numpy as np

from .. import features as feat
from .. import rotations as rot
from ..data import pad_reflect, windows
from ..judge import clip_features, judge_joints
from ..motion import Motion

FPS, WINDOW, STRIDE = 30.0, 32, 8
# rfft bins of a 32-frame window at 30 fps are 0.94 Hz apart: bands of about 1, 2, 3, 4-5, 5.6-7.5
# and 8.4-15 Hz; bin 0 (the mean) is left out, so posture cannot leak into the spectrum.
BANDS = ((1, 2), (2, 3), (3, 4), (4, 6), (6, 9), (9, 17))
REPRESENTATIONS = ("pose", "rotation", "spectrum")


def window_vectors(motion: Motion, kind: str, stride: int = STRIDE) -> np.ndarray:
    """Vectors ``(N, D)`` of the windows of ``motion`` in representation ``kind``."""
    if kind == "pose":
        return _stats(_windows(clip_features(motion, FPS, WINDOW), stride))
    if kind == "rotation":
        return _stats(_windows(rotation_frames(motion), stride))
    if kind == "spectrum":
        return band_energy(_windows(clip_features(motion, FPS, WINDOW), stride))
    raise ValueError(f"unknown representation {kind!r} (expected one of {', '.join(REPRESENTATIONS)})")


def _windows(x: np.ndarray, stride: int) -> np.ndarray:
    """Windows ``(N, W, C)`` of per-frame features ``x (T, C)`` (T >= WINDOW)."""
    return np.stack([x[s:s + WINDOW] for s in windows(len(x), WINDOW, stride)])


def _stats(w: np.ndarray) -> np.ndarray:
    """``(N, W, C)`` -> ``(N, 2C)`` mean and std over the window."""
    return np.concatenate([w.mean(1), w.std(1)], axis=1).astype(np.float32)


def rotation_frames(motion: Motion) -> np.ndarray:
    """``(T, 4J')`` per frame at 30 fps: rotation vectors (radians) of the ``judge_joints``' local
    rotations, root heading removed, and their angular speeds (radians per second)."""
    m = feat.resample(motion, FPS)
    if m.n_frames < WINDOW:
        m = pad_reflect(m, WINDOW)
    tj = feat.trajectory_joint(m.skeleton)
    q, _ = feat.remove_heading(m.rotations, m.skeleton.parents, tj)
    q = q[:, judge_joints(m.skeleton)]  # (T, J', 4)
    step = rot.multiply(q[1:], rot.conjugate(q[:-1]))
    speed = np.concatenate([np.zeros((1, q.shape[1])), _angle(step)]) * FPS  # (T, J')
    return np.concatenate([rotation_vector(q).reshape(len(q), -1), speed], axis=1).astype(np.float32)


def _angle(q: np.ndarray) -> np.ndarray:
    """Rotation angle in [0, pi] of unit quaternions ``(..., 4)`` (w first)."""
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def rotation_vector(q: np.ndarray) -> np.ndarray:
    """Axis times angle ``(..., 3)`` of unit quaternions ``(..., 4)``; q and -q give the same vector."""
    q = np.where(q[..., :1] < 0, -q, q)  # w >= 0: the angle is at most pi
    norm = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(norm, q[..., :1])
    return q[..., 1:] * np.where(norm > 1e-12, angle / np.maximum(norm, 1e-12), 2.0)


def band_energy(w: np.ndarray) -> np.ndarray:
    """``(N, W, C)`` windows -> ``(N, C * len(BANDS))`` log mean power per band, per channel (each
    channel's mean removed, a Hann taper against the window's edges)."""
    taper = np.hanning(w.shape[1])[None, :, None]
    power = np.abs(np.fft.rfft((w - w.mean(1, keepdims=True)) * taper, axis=1)) ** 2  # (N, F, C)
    bands = np.stack([power[:, a:b].mean(1) for a, b in BANDS], axis=-1)  # (N, C, B)
    return np.log(bands + 1e-6).reshape(len(w), -1).astype(np.float32)
