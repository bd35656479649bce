"""Helpers for the BVH tests: synthetic files written from strings, independent rotation maths.

Imported by the test modules (pytest puts this folder on sys.path); nothing here reads shared data.
"""
from __future__ import annotations

import signal
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")


@dataclass
class J:
    """One joint of a synthetic skeleton: name, parent index, offset, channel names as written."""

    name: str
    parent: int
    offset: tuple[float, float, float]
    channels: tuple[str, ...]
    brace_on_line: bool = False
    end_site: tuple[float, float, float] | None = field(default=None)


def rot_channels(order: str, case: str = "rotation") -> tuple[str, ...]:
    return tuple(a + case for a in order)


POS = ("Xposition", "Yposition", "Zposition")


def bvh_text(joints: list[J], frames, frame_time: str = "0.0083333", nl: str = "\n",
             indent: str = "\t", frames_declared: int | None = None, number=repr) -> str:
    """BVH text of ``joints`` (parents before children) with frame rows ``frames`` (numbers or
    strings). Leaves get an End Site (``end_site`` or 1/4 of the joint's offset)."""
    children = {k: [c for c, j in enumerate(joints) if j.parent == k] for k in range(len(joints))}
    out = ["HIERARCHY" + nl]

    def fmt(x) -> str:
        return x if isinstance(x, str) else number(float(x))

    def emit(k: int, depth: int) -> None:
        j = joints[k]
        ind = indent * depth
        kind = "ROOT" if j.parent < 0 else "JOINT"
        if j.brace_on_line:
            out.append(f"{ind}{kind} {j.name} {{{nl}")
        else:
            out.append(f"{ind}{kind} {j.name}{nl}{ind}{{{nl}")
        out.append(f"{ind}{indent}OFFSET {' '.join(fmt(x) for x in j.offset)}{nl}")
        out.append(f"{ind}{indent}CHANNELS {len(j.channels)}{''.join(' ' + c for c in j.channels)}{nl}")
        for c in children[k]:
            emit(c, depth + 1)
        if not children[k]:
            es = j.end_site if j.end_site is not None else tuple(0.25 * np.asarray(j.offset) + (0, 1, 0))
            out.append(f"{ind}{indent}End Site{nl}{ind}{indent}{{{nl}"
                       f"{ind}{indent * 2}OFFSET {' '.join(fmt(x) for x in es)}{nl}{ind}{indent}}}{nl}")
        out.append(f"{ind}}}{nl}")

    emit(0, 0)
    rows = [list(r) for r in frames]
    n = len(rows) if frames_declared is None else frames_declared
    out.append(f"MOTION{nl}Frames: {n}{nl}Frame Time: {frame_time}{nl}")
    for r in rows:
        out.append(" ".join(fmt(x) for x in r) + nl)
    return "".join(out)


def mixed_skeleton() -> list[J]:
    """Seven joints: a 6-channel root (positions first), then one joint per remaining rotation
    order, one of them with position channels too; covers all six orders."""
    return [
        J("Hips", -1, (1.0, 2.0, 3.0), POS + rot_channels("ZXY")),
        J("a:Spine", 0, (0.0, 10.0, 0.0), rot_channels("XYZ")),
        J("a:Neck", 1, (0.0, 8.0, 1.0), rot_channels("XZY")),
        J("LeftArm", 1, (5.0, 6.0, 0.0), rot_channels("YXZ")),
        J("LeftHand", 3, (7.0, 0.0, 0.5), POS + rot_channels("YZX")),
        J("RightLeg", 0, (-3.0, -9.0, 0.0), rot_channels("ZYX")),
        J("RightFoot", 5, (0.0, -12.0, 2.0), ()),  # no channels at all
    ]


def axis_matrix(axis: str, deg: float) -> np.ndarray:
    """Textbook active rotation matrix about X, Y or Z (independent of msxfer)."""
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    if axis == "X":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "Y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def euler_matrix(order: str, degs) -> np.ndarray:
    """``R = R_first @ R_second @ R_third`` (the BVH reading of a CHANNELS order)."""
    m = np.eye(3)
    for axis, d in zip(order, degs):
        m = m @ axis_matrix(axis, d)
    return m


def quat_matrix(q) -> np.ndarray:
    """Matrix of a unit quaternion (w, x, y, z), written out independently of msxfer."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def fk_positions(parents, offsets, local_mats, local_trans) -> np.ndarray:
    """World positions ``(J, 3)`` of one frame from local matrices and translations (plain loops)."""
    n = len(parents)
    world_m = [None] * n
    world_p = [None] * n
    for k in range(n):
        p = parents[k]
        if p < 0:
            world_m[k] = local_mats[k]
            world_p[k] = np.asarray(local_trans[k], dtype=float)
        else:
            world_m[k] = world_m[p] @ local_mats[k]
            world_p[k] = world_p[p] + world_m[p] @ np.asarray(local_trans[k], dtype=float)
    return np.array(world_p)


def write(path: Path, content: str | bytes) -> Path:
    if isinstance(content, str):
        path.write_bytes(content.encode("utf-8"))
    else:
        path.write_bytes(content)
    return path


class TimeBound(Exception):
    """An operation ran past its time bound."""


@contextmanager
def time_bound(seconds: float):
    """Raise TimeBound if the block runs longer than ``seconds`` (SIGALRM; main thread, POSIX).

    Also checks the elapsed wall time at the end, so a block that cannot be interrupted still
    fails afterwards."""
    def on_alarm(signum, frame):
        raise TimeBound(f"took longer than {seconds} s")

    use_alarm = hasattr(signal, "setitimer")
    if use_alarm:
        old = signal.signal(signal.SIGALRM, on_alarm)
        signal.setitimer(signal.ITIMER_REAL, seconds)
    start = time.perf_counter()
    try:
        yield
    finally:
        if use_alarm:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old)
    elapsed = time.perf_counter() - start
    if elapsed > seconds:
        raise TimeBound(f"took {elapsed:.2f} s, more than {seconds} s")
