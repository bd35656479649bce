"""The evaluation's panel on foreign-skeleton versions of the Xia test split, beside the native one.

Every test content x every target style at strength 1 (style clips chosen as ``evaluate`` does,
another content of that style). Native: the clips as they are. Foreign: each content re-expressed
with Mixamo names, A-pose arms and centimetres, each style clip with 3ds Max Biped names in inches
and a Z-up world (``msxfer.rig.reexpress``); the output is read back onto the checkpoint's skeleton
(``Rig.onto``) for the judges, which read that skeleton only. That read-back has nothing for the
checkpoint's joints without a role (the fingers, which the file keeps as they were) and gives them
the training mean; so the native outputs are also scored read the same way ("native, read as the
foreign": their roleless joints at those values), which isolates what the mapping changes in the
transfer from what the read-back cannot carry (the rotation judge reads the fingers' own rotation
and speed). Every judge of ``evaluate``'s panel
(trained on the training files, or reused from its cache) scores both; the worst is the figure. A
transfer refused as implausible is a miss for every judge, as in ``evaluate``.

    python benchmarks/rig_foreign.py [--every K] [--checkpoint CKPT] [--split test]
    (K: every K-th content, default 1)
"""
from __future__ import annotations

import time

import numpy as np

from common import MIXAMO_CM, XIA, panel, parser, single_thread, split_and_checkpoint, style_pairs
from msxfer.evaluation.transfers import transfer_or_refusal
from msxfer.rig import checkpoint_rig
from msxfer.rig.reexpress import reexpress
from msxfer.pipeline import style_from_motions

CONTENT_AS = MIXAMO_CM
STYLE_AS = dict(names="biped", up="Z", scale=2.54)


def run(every: int = 1, checkpoint: str | None = None, which: str = "test") -> dict:
    split, ck = split_and_checkpoint(XIA, which, checkpoint)
    members = panel(split, ck, log=print)
    clips = split.test
    pick, styles = style_pairs(clips)
    stats = {"native": {}, "foreign": {}}
    outs = {"native": [], "foreign": [], "native-read": []}
    refused = {"native": [], "foreign": []}  # refused as implausible: a miss for every judge
    rows, seconds = [], {"native": 0.0, "foreign": 0.0}
    for i, clip in enumerate(clips[::every]):
        i *= every
        foreign = reexpress(clip.motion, **CONTENT_AS)
        rig = checkpoint_rig(foreign, ck)
        for s in styles:
            j = pick[(i, s)]
            for kind, content, style_motion in (("native", clip.motion, clips[j].motion),
                                                ("foreign", foreign, None)):
                if j not in stats[kind]:
                    m = clips[j].motion if kind == "native" else reexpress(clips[j].motion, **STYLE_AS)
                    stats[kind][j] = style_from_motions([(m, clips[j].name)], ck)
                t0 = time.perf_counter()
                out, no = transfer_or_refusal(content, stats[kind][j], ck, 1.0, clip.name, True)
                seconds[kind] += time.perf_counter() - t0
                refused[kind].append(no)
                outs[kind].append(out if kind == "native" else rig.onto(out))
                if kind == "native":
                    outs["native-read"].append(_as_read_back(out, rig))
            rows.append((clip.style, s, clip.content))
    result = {"transfers": len(rows), "judges": [m.name for m in members],
              "refused_by_one_only": int(sum(a != b for a, b in zip(refused["native"], refused["foreign"])))}
    refused["native-read"] = refused["native"]
    for kind in ("native", "foreign", "native-read"):
        per = {}
        for m in members:
            pred_s, pred_c = m.judge.predict(outs[kind])
            per[m.name] = dict(style=float(np.mean([p == r[1] and not no for p, r, no in zip(pred_s, rows, refused[kind])])),
                               content=float(np.mean([p == r[2] and not no for p, r, no in zip(pred_c, rows, refused[kind])])))
        result[kind] = dict(judges=per, style=min(v["style"] for v in per.values()), refused=int(sum(refused[kind])),
                            content=min(v["content"] for v in per.values()),
                            seconds_per_transfer=seconds.get(kind, seconds["native"]) / len(rows))
    return result


def _as_read_back(out, rig):
    """A native output with the checkpoint's joints that have no role at the values ``rig.onto``
    gives them (the training mean), as a foreign output is read back."""
    rotations = out.rotations.copy()
    roleless = sorted(set(range(out.skeleton.n_joints)) - rig.ck_roles.mapped())
    rotations[:, roleless] = rig.fill[roleless]
    return out.copy(rotations=rotations)


if __name__ == "__main__":
    ap = parser(__doc__, checkpoint=True, split="test")
    ap.add_argument("--every", type=int, default=1, help="every K-th content only")
    args = ap.parse_args()
    single_thread()
    r = run(args.every, args.checkpoint, args.split)
    print(f"{r['transfers']} transfers at strength 1, style / content kept per judge of the panel")
    for kind in ("native", "foreign", "native-read"):
        x = r[kind]
        cells = " | ".join(f"{n} {100 * v['style']:.1f}% / {100 * v['content']:.1f}%" for n, v in x["judges"].items())
        print(f"{kind:11s} worst {100 * x['style']:.1f}% / {100 * x['content']:.1f}% | {cells} | "
              f"refused {x['refused']} | {x['seconds_per_transfer']:.3f} s per transfer")
    print(f"transfers refused as implausible in one version and not the other: {r['refused_by_one_only']}")
    gaps = [max(abs(r["native"]["judges"][n][k] - r["foreign"]["judges"][n][k]) for k in ("style", "content"))
            for n in r["judges"]]
    print(f"largest native - foreign difference of any judge: {100 * max(gaps):.1f} points")
    gaps = [max(abs(r["native-read"]["judges"][n][k] - r["foreign"]["judges"][n][k]) for k in ("style", "content"))
            for n in r["judges"]]
    print(f"largest difference of any judge, native read as the foreign is: {100 * max(gaps):.1f} points")
