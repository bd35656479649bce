"""Build the example content clips from joint-angle curves on the default checkpoint's skeleton.

    python examples/make_examples.py            # writes examples/walk.bvh and examples/run.bvh

The clips are procedural (sine curves per joint on top of the mean pose stored in the checkpoint, a
root that moves forward and bobs), made by this script alone: no dataset file is read or copied.
The skeleton (joint names, offsets, channels) is the one stored in the shipped checkpoint, so the
clips can be styled by it directly.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

import msxfer
from msxfer import rotations as rot
from msxfer.motion import Motion

HERE = Path(__file__).resolve().parent


def base_pose(ck) -> np.ndarray:
    """Per-joint rest rotations ``(J, 4)``: the mean pose stored in the checkpoint's normaliser.

    Starting the curves from the pose the model was trained around (legs under the hips, arms down,
    a slight forward lean) keeps the example inside what the model knows; a T-pose base would not.
    """
    return rot.normalize(np.asarray(ck.x_norm.mean).reshape(-1, 4))


def gait(ck, seconds: float, fps: float, period: float, speed: float, stride: float,
         knee: float, arm: float, bob: float, lean: float) -> Motion:
    """A symmetric gait: sine curves (degrees) on top of ``base_pose``; speed in file units/s.

    Axes of the CMU/Xia skeleton: +Y up, the character faces +Z, the legs swing about X (negative
    X brings the foot forward), the arms swing about Y after hanging down.
    """
    sk = ck.skeleton
    n = int(round(seconds * fps))
    t = np.arange(n) / fps
    ph = 2 * np.pi * t / period
    euler = np.zeros((n, sk.n_joints, 3))  # per joint (Z, Y, X) degrees, the file's channel order

    def set_(name: str, z=0.0, y=0.0, x=0.0):
        j = sk.index(name)
        euler[:, j] = np.stack(np.broadcast_arrays(z, y, x), -1)

    for side, sgn, shift in (("Left", -1.0, 0.0), ("Right", 1.0, np.pi)):
        p = ph + shift
        set_(f"{side}UpLeg", x=-stride * np.sin(p))
        set_(f"{side}Leg", x=knee * (np.clip(np.sin(p + 1.2), 0, None) ** 1.5 - 0.3))
        set_(f"{side}Foot", x=10.0 * np.sin(p + 0.6))
        set_(f"{side}Arm", y=sgn * arm * np.sin(p))
        set_(f"{side}ForeArm", y=-sgn * 0.3 * arm * (1 + np.sin(p)))
    set_("Hips", z=2.0 * np.sin(ph), y=3.0 * np.sin(ph + 0.3), x=1.0 * np.sin(2 * ph))
    for side, sgn in (("L", -1.0), ("R", 1.0)):
        set_(f"{side}HipJoint", z=0.7 * np.sin(ph), y=sgn * 0.7 * np.sin(2 * ph))
    for side, sgn in (("Left", -1.0), ("Right", 1.0)):
        set_(f"{side}Shoulder", z=sgn * 1.0 * np.sin(2 * ph), y=sgn * 1.5 * np.sin(ph))
    set_("LowerBack", x=-lean + 1.0 * np.sin(2 * ph), y=2.0 * np.sin(ph), z=1.0 * np.sin(ph))
    set_("Spine", x=0.7 * np.sin(2 * ph + 0.5), y=-1.5 * np.sin(ph))
    set_("Spine1", y=-2.0 * np.sin(ph), z=-0.7 * np.sin(ph))
    set_("Neck", x=1.0 * np.sin(2 * ph + 1.0), y=1.5 * np.sin(ph + np.pi))
    set_("Neck1", x=0.7 * np.sin(2 * ph))
    moving = np.ptp(euler, axis=0) > 0  # (J, 3): only angles the gait moves sway
    euler += moving * _wobble(euler.shape, fps, seed=int(period * 1000))
    rotations = rot.multiply(base_pose(ck)[None], rot.euler_to_quat(np.radians(euler), "ZYX"))
    translations = np.broadcast_to(sk.offsets, (n, sk.n_joints, 3)).copy()
    hip_height = -sk.offsets[sk.index("LeftLeg")][1] - sk.offsets[sk.index("LeftFoot")][1] + 2.0
    translations[:, 0] = np.stack([0.3 * np.sin(ph), hip_height + bob * np.cos(2 * ph), speed * t], -1)
    return Motion(sk, rotations, translations, 1.0 / fps)


def _wobble(shape: tuple, fps: float, seed: int, degrees: float = 0.5) -> np.ndarray:
    """Smooth random sway of a degree or two on every angle that moves: captured motion is never
    perfectly periodic, and a model trained on capture treats perfectly clean channels as unusual
    (AdaIN scales each latent channel's variation to the style's)."""
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal(shape)
    k = int(fps * 0.25)
    kernel = np.hanning(2 * k + 1)
    kernel /= kernel.sum()
    smooth = np.apply_along_axis(lambda v: np.convolve(v, kernel, mode="same"), 0, noise)
    return degrees * smooth / max(smooth.std(), 1e-9)


def main() -> None:
    ck = msxfer.load_checkpoint()
    walk = gait(ck, seconds=4.0, fps=120.0, period=1.1, speed=20.0, stride=22.0, knee=55.0,
                arm=18.0, bob=0.25, lean=2.0)
    run = gait(ck, seconds=3.0, fps=120.0, period=0.7, speed=45.0, stride=38.0, knee=95.0,
               arm=35.0, bob=0.6, lean=8.0)
    for name, m in (("walk", walk), ("run", run)):
        path = HERE / f"{name}.bvh"
        msxfer.write_bvh(path, m)
        print(f"{path}: {m.n_frames} frames at {m.fps:g} fps")


if __name__ == "__main__":
    main()
