"""Synthetic BVH files with known joint-angle curves, for tests that must not need shared data.

A 9-joint humanoid-ish skeleton (root ``Hips`` with 6 channels in YXZ rotation order, every other
joint 3 rotation channels in ZYX order like Xia). Every rotation channel is a sine of known amplitude; a *style*
scales the amplitudes and adds a posture offset, so clips of different styles differ in exactly
the statistics AdaIN looks at. The root walks forward along its heading (``heading_deg`` about
+Y, 0 = +Z) at a constant speed with a vertical bob.

Also here, because ``tests/conftest.py``'s plain function ``xia_test_files()`` cannot be imported
from test modules (``import conftest`` resolves to ``tests/model/conftest.py`` once pytest has
collected that folder): ``manifest_files``, an independent reader of a shared data manifest.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

# name, parent, offset (cm), child of an End Site (offset) or None
JOINTS = (
    ("Hips", -1, (0.0, 0.0, 0.0)),
    ("Spine", 0, (0.0, 10.0, 0.0)),
    ("Head", 1, (0.0, 30.0, 0.0)),
    ("LeftArm", 1, (15.0, 25.0, 0.0)),
    ("RightArm", 1, (-15.0, 25.0, 0.0)),
    ("LeftUpLeg", 0, (9.0, -5.0, 0.0)),
    ("LeftLeg", 5, (0.0, -42.0, 0.0)),
    ("RightUpLeg", 0, (-9.0, -5.0, 0.0)),
    ("RightLeg", 7, (0.0, -42.0, 0.0)),
)
END_SITES = {"Head": (0.0, 12.0, 0.0), "LeftArm": (30.0, 0.0, 0.0), "RightArm": (-30.0, 0.0, 0.0),
             "LeftLeg": (0.0, -40.0, 0.0), "RightLeg": (0.0, -40.0, 0.0)}
ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Yrotation", "Xrotation", "Zrotation")
JOINT_CHANNELS = ("Zrotation", "Yrotation", "Xrotation")

# style -> (amplitude scale, posture offset in degrees added to every non-root rotation channel)
STYLES = {"calm": (1.0, 0.0), "wild": (2.5, 8.0), "stiff": (0.35, -6.0)}
# per joint base amplitudes in degrees, in the joint's channel order (root Y X Z, others Z Y X); the
# root's yaw comes first in its order, so it is the heading exactly and turning it turns the whole take
AMPLITUDES = np.array([
    [0.0, 2.0, 3.0],    # Hips: heading, pitch, sway
    [4.0, 6.0, 3.0],    # Spine
    [5.0, 8.0, 6.0],    # Head
    [20.0, 10.0, 35.0],  # LeftArm
    [20.0, 10.0, 35.0],  # RightArm
    [4.0, 5.0, 30.0],   # LeftUpLeg
    [2.0, 2.0, 40.0],   # LeftLeg
    [4.0, 5.0, 30.0],   # RightUpLeg
    [2.0, 2.0, 40.0],   # RightLeg
])
STEP_HZ = 1.0  # one gait cycle per second


def channel_values(style: str = "calm", frames: int = 120, fps: float = 30.0, heading_deg: float = 0.0,
                   phase: float = 0.0, speed: float = 120.0, spin_joint: str | None = None) -> np.ndarray:
    """Channel values ``(frames, 36)`` in file order (degrees, cm).

    ``spin_joint`` makes that joint's second channel (Y for a non-root joint) turn steadily through two full turns over the clip
    (quaternion signs then flip in the Euler -> quaternion conversion, which features must undo).
    """
    scale, offset = STYLES[style]
    t = np.arange(frames) / fps
    cols = []
    yaw = np.radians(heading_deg)
    dist = speed * t
    cols += [dist * np.sin(yaw), 92.0 + 2.0 * np.sin(4 * np.pi * STEP_HZ * t), dist * np.cos(yaw)]
    for j, (name, _, _) in enumerate(JOINTS):
        for a, amp in enumerate(AMPLITUDES[j]):
            wave = scale * amp * np.sin(2 * np.pi * STEP_HZ * t + phase + 0.7 * j + 1.3 * a)
            if j == 0 and a == 0:
                value = np.full(frames, heading_deg)
            elif j == 0:
                value = wave
            else:
                value = wave + offset
            if name == spin_joint and a == 1:
                value = (720.0 * t / max(t[-1], 1e-9) + 180.0) % 360.0 - 180.0  # wrapped, as exporters write
            cols.append(value)
    return np.stack(cols, axis=-1)


def hierarchy_text(joints=JOINTS, newline: str = "\n") -> str:
    """HIERARCHY block (up to and including ``MOTION``) of ``joints``."""
    children = {k: [i for i, j in enumerate(joints) if j[1] == k] for k in range(len(joints))}
    out = ["HIERARCHY"]

    def emit(k: int, depth: int) -> None:
        name, parent, off = joints[k]
        ind = "  " * depth
        out.append(f"{ind}{'ROOT' if parent < 0 else 'JOINT'} {name}")
        out.append(f"{ind}{{")
        out.append(f"{ind}  OFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        chans = ROOT_CHANNELS if parent < 0 else JOINT_CHANNELS
        out.append(f"{ind}  CHANNELS {len(chans)} {' '.join(chans)}")
        for c in children[k]:
            emit(c, depth + 1)
        if not children[k]:
            e = END_SITES.get(name, (0.0, 5.0, 0.0))
            out.extend([f"{ind}  End Site", f"{ind}  {{",
                        f"{ind}    OFFSET {e[0]:.6f} {e[1]:.6f} {e[2]:.6f}", f"{ind}  }}"])
        out.append(f"{ind}}}")

    emit(0, 0)
    out.append("MOTION")
    return newline.join(out) + newline


def bvh_text(values: np.ndarray, frame_time: float | str = 1 / 30, joints=JOINTS) -> str:
    """A whole BVH file: ``joints``' hierarchy and frames ``values (T, C)``."""
    ft = frame_time if isinstance(frame_time, str) else f"{frame_time:.7f}"
    rows = "".join(" ".join(f"{v:.6f}" for v in row) + "\n" for row in values)
    return hierarchy_text(joints) + f"Frames: {len(values)}\nFrame Time: {ft}\n" + rows


def write_clip(path: Path, style: str = "calm", frames: int = 120, fps: float = 30.0,
               frame_time_text: str | None = None, **kw) -> Path:
    """Write one synthetic clip; returns its path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    values = channel_values(style, frames, fps, **kw)
    path.write_text(bvh_text(values, frame_time_text or 1.0 / fps), encoding="utf-8")
    return path


def write_dataset(folder: Path, styles=tuple(STYLES), contents: int = 2, takes: int = 2,
                  frames: int = 96, fps: float = 30.0, name: str = "{style}_{content:02d}_{take:03d}.bvh"
                  ) -> list[Path]:
    """``styles x contents x takes`` clips named like Xia's files (``{style}_{content}_{take}``)."""
    out = []
    for s in styles:
        for c in range(1, contents + 1):
            for k in range(takes):
                out.append(write_clip(Path(folder) / name.format(style=s, content=c, take=k), s, frames, fps,
                                      heading_deg=37.0 * c + 11.0 * k, phase=0.5 * k + c))
    return out


def other_skeleton_text(frames: int = 60) -> str:
    """A clip whose skeleton has an extra joint (a tail) and no ``Head``."""
    joints = tuple(j if j[0] != "Head" else ("Tail", 1, (0.0, -10.0, -10.0)) for j in JOINTS)
    values = channel_values("calm", frames)
    return bvh_text(values, 1 / 30, joints)


def manifest_files(folder: Path, column: str, value: str) -> list[Path]:
    """Files of ``folder/MANIFEST.tsv`` whose ``column`` equals ``value`` (e.g. the Xia test split)."""
    rows = [line.split("\t") for line in (Path(folder) / "MANIFEST.tsv").read_text().splitlines() if line]
    head = rows[0]
    fi, ci = head.index("file"), head.index(column)
    return [Path(folder) / r[fi] for r in rows[1:] if len(r) > ci and r[ci] == value]


def manifest_column(folder: Path, column: str) -> dict[str, str]:
    """``file -> column value`` of ``folder/MANIFEST.tsv``."""
    rows = [line.split("\t") for line in (Path(folder) / "MANIFEST.tsv").read_text().splitlines() if line]
    head = rows[0]
    fi, ci = head.index("file"), head.index(column)
    return {r[fi]: r[ci] for r in rows[1:] if len(r) > ci}
