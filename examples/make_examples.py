"""Build the example content clips from joint-angle curves on the default checkpoint's skeleton.

    python examples/make_examples.py            # writes examples/walk.bvh and examples/run.bvh

The clips are procedural (sine curves per joint, a root that moves forward and bobs), made by this
script alone: no dataset file is read or copied. The skeleton (joint names, offsets, channels) is
the one stored in the shipped checkpoint, so the clips can be styled by it directly.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

import msxfer
from msxfer import rotations as rot
from msxfer.motion import Motion

HERE = Path(__file__).resolve().parent


def gait(skeleton, seconds: float, fps: float, period: float, speed: float, stride: float,
         knee: float, arm: float, bob: float, lean: float) -> Motion:
    """A symmetric gait on the CMU/Xia skeleton; angles in degrees, speed in file units/s.

    Axes of that skeleton: +Y up, the character faces +Z, the legs swing about X (negative X
    brings the foot forward), the arms hang down after a Z rotation of about -78 / +78 degrees.
    """
    n = int(round(seconds * fps))
    t = np.arange(n) / fps
    ph = 2 * np.pi * t / period
    sk = skeleton
    euler = np.zeros((n, sk.n_joints, 3))  # per joint (Z, Y, X) degrees, the file's channel order

    def set_(name: str, z=0.0, y=0.0, x=0.0):
        j = sk.index(name)
        euler[:, j] = np.stack(np.broadcast_arrays(z, y, x), -1)

    for side, sgn, shift in (("Left", -1.0, 0.0), ("Right", 1.0, np.pi)):
        p = ph + shift
        set_(f"{side}UpLeg", z=sgn * 20.0, x=-10.0 - stride * np.sin(p))
        set_(f"{side}Leg", x=8.0 + knee * np.clip(np.sin(p + 1.2), 0, None) ** 1.5)
        set_(f"{side}Foot", x=-5.0 + 10.0 * np.sin(p + 0.6))
        set_(f"{side}ToeBase", x=-30.0)
        set_(f"{side}Arm", z=sgn * 78.0, y=sgn * arm * np.sin(p + np.pi) * -1.0)
        set_(f"{side}ForeArm", y=sgn * -25.0 - sgn * 0.3 * arm * (1 + np.sin(p)))
    set_("LowerBack", x=-lean, y=3.0 * np.sin(ph))
    set_("Spine1", y=-4.0 * np.sin(ph))
    set_("Neck", x=lean * 0.5)
    rotations = rot.euler_to_quat(np.radians(euler), "ZYX")
    translations = np.broadcast_to(sk.offsets, (n, sk.n_joints, 3)).copy()
    hip_height = -sk.offsets[sk.index("LeftLeg")][1] - sk.offsets[sk.index("LeftFoot")][1] + 2.0
    translations[:, 0] = np.stack([0.3 * np.sin(ph), hip_height + bob * np.cos(2 * ph), speed * t], -1)
    return Motion(sk, rotations, translations, 1.0 / fps)


def main() -> None:
    ck = msxfer.load_checkpoint()
    walk = gait(ck.skeleton, seconds=4.0, fps=120.0, period=1.1, speed=20.0, stride=22.0, knee=55.0,
                arm=18.0, bob=0.25, lean=2.0)
    run = gait(ck.skeleton, seconds=3.0, fps=120.0, period=0.7, speed=45.0, stride=38.0, knee=95.0,
               arm=35.0, bob=0.6, lean=8.0)
    for name, m in (("walk", walk), ("run", run)):
        path = HERE / f"{name}.bvh"
        msxfer.write_bvh(path, m)
        print(f"{path}: {m.n_frames} frames at {m.fps:g} fps")


if __name__ == "__main__":
    main()
