"""How far one clip's motion frames stray from the training data's, on the checkpoint's own skeleton.

A reading from joint positions (``msxfer/rig/motion_frames.py``) turns each joint of a clip by the
difference between that clip's motion frame and the average over the training clips. On the training
skeleton itself that turn would be the identity if every frame were fixed in its joint; what it is per
clip is what such a reading moves in a file that needs no mapping. Prints per joint the median and the
largest angle over the Xia training files (every ``--every``-th), for the hinge reading and the body
reading, and the share of clips whose limbs bend enough to tell their hinge.

    python benchmarks/motion_frames_spread.py [--every 6]
"""
from __future__ import annotations

import numpy as np

from common import XIA, manifest_files, parser


def angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(2 * np.arccos(np.clip(abs(np.sum(a * b)), 0.0, 1.0))))


def run(every: int) -> None:
    from msxfer.bvh import read_bvh
    from msxfer.rig import find_roles
    from msxfer.rig.motion_frames import clip_frames, fit_checkpoint_frames

    motions = [read_bvh(f) for f in manifest_files(XIA, "train")[::every]]
    roles = find_roles(motions[0].skeleton)
    mean = fit_checkpoint_frames(motions, roles)
    per = [clip_frames(m, roles) for m in motions]
    names = motions[0].skeleton.names
    print(f"{len(motions)} training clips; angle (degrees) between each clip's frame and the average")
    print(f"{'joint':14s} {'hinge median':>12s} {'max':>7s} {'body median':>12s} {'max':>7s} {'told':>5s}")
    for j in sorted(mean):
        h = [angle(f[j][0], mean[j][0]) for f, _ in per]
        b = [angle(f[j][1], mean[j][1]) for f, _ in per]
        told = np.mean([t[j] for _, t in per])
        print(f"{names[j]:14s} {np.median(h):12.2f} {max(h):7.2f} {np.median(b):12.2f} {max(b):7.2f} {told:5.2f}")


if __name__ == "__main__":
    ap = parser(__doc__)
    ap.add_argument("--every", type=int, default=6, help="every K-th training file (default: %(default)s)")
    run(ap.parse_args().every)
