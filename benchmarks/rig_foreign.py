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

With ``--random N`` the foreign versions are N seeded random rigs instead (``msxfer.rig.random_rig``:
any rest pose, joint axes, names, units, up axis, channel orders, inserted twist joints, removed
fingers and toes), seed s for the contents and s + 1000 for the style clips; each rig is scored beside
the native clips.

    python benchmarks/rig_foreign.py [--every K] [--checkpoint CKPT] [--split test] [--random N]
    (K: every K-th content, default 1)
"""
from __future__ import annotations

import time

import numpy as np

from common import MIXAMO_CM, XIA, panel, parser, single_thread, split_and_checkpoint, style_pairs
from msxfer.evaluation.transfers import transfer_or_refusal
from msxfer.rig import checkpoint_rig
from msxfer.rig.random_rig import random_rig
from msxfer.rig.reexpress import reexpress
from msxfer.pipeline import TransferError, prepare, style_from_motions

CONTENT_AS = MIXAMO_CM
STYLE_AS = dict(names="biped", up="Z", scale=2.54)


def _rigs(seeds: list[int] | None) -> dict:
    """Per foreign version its name and how it writes a content and a style clip."""
    if not seeds:
        return {"foreign": (lambda m: reexpress(m, **CONTENT_AS), lambda m: reexpress(m, **STYLE_AS))}
    return {f"rig {s}": ((lambda m, s=s: random_rig(m, s)[0]), (lambda m, s=s: random_rig(m, s + 1000)[0]))
            for s in seeds}


def run(every: int = 1, checkpoint: str | None = None, which: str = "test", seeds: list[int] | None = None) -> dict:
    split, ck = split_and_checkpoint(XIA, which, checkpoint)
    members = panel(split, ck, log=print)
    clips = split.test
    pick, styles = style_pairs(clips)
    rigs = _rigs(seeds)
    kinds = ["native", *rigs]
    stats = {k: {} for k in kinds}
    outs = {k: [] for k in kinds} | {"native-read": []}
    refused = {k: [] for k in kinds}  # refused as implausible: a miss for every judge
    rows, seconds = [], dict.fromkeys(kinds, 0.0)
    held = {k: [] for k in kinds}
    for i, clip in enumerate(clips[::every]):
        i *= every
        versions = {k: as_content(clip.motion) for k, (as_content, _) in rigs.items()}
        mapped = {k: checkpoint_rig(f, ck) for k, f in versions.items()}
        for k, f in (("native", clip.motion), *versions.items()):
            try:
                held[k].append(len(prepare(f, ck, clip.name).held))
            except TransferError:  # refused as mostly held: every joint it could style is held
                held[k].append(len(ck.skeleton.names))
        rig = next(iter(mapped.values()))
        native_rig = checkpoint_rig(clip.motion, ck)  # a checkpoint with motion frames maps every file
        for s in styles:
            j = pick[(i, s)]
            for kind, content in (("native", clip.motion), *versions.items()):
                if j not in stats[kind]:
                    m = clips[j].motion if kind == "native" else rigs[kind][1](clips[j].motion)
                    try:
                        stats[kind][j] = style_from_motions([(m, clips[j].name)], ck)
                    except TransferError:  # a style clip refused as mostly held
                        stats[kind][j] = None
                t0 = time.perf_counter()
                try:
                    if stats[kind][j] is None:
                        raise TransferError("no style")
                    out, no = transfer_or_refusal(content, stats[kind][j], ck, 1.0, clip.name, True)
                except TransferError:  # refused as mostly held: a miss, judged on the content as it is
                    out, no = content, True
                seconds[kind] += time.perf_counter() - t0
                refused[kind].append(no)
                outs[kind].append(out if kind == "native" else mapped[kind].onto(out))
                if kind == "native" and not seeds:
                    outs["native-read"].append(_as_read_back(out, rig))
                elif kind == "native" and native_rig is not None:  # read back as the rigs' outputs are
                    outs["native-read"].append(native_rig.onto(out))
            rows.append((clip.style, s, clip.content))
    result = {"transfers": len(rows), "judges": [m.name for m in members], "kinds": kinds,
              "refused_by_one_only": {k: int(sum(a != b for a, b in zip(refused["native"], refused[k]))) for k in rigs},
              "held": {k: (float(np.mean(v)), int(np.max(v))) for k, v in held.items()}}
    refused["native-read"] = refused["native"]
    for kind in kinds + (["native-read"] if len(outs["native-read"]) == len(rows) else []):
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
    ap.add_argument("--random", type=int, default=0, help="N seeded random rigs instead of the fixed one")
    args = ap.parse_args()
    single_thread()
    r = run(args.every, args.checkpoint, args.split, list(range(args.random)) or None)
    print(f"{r['transfers']} transfers at strength 1, style / content kept per judge of the panel")
    for kind in r["kinds"] + (["native-read"] if "native-read" in r else []):
        x = r[kind]
        cells = " | ".join(f"{n} {100 * v['style']:.1f}% / {100 * v['content']:.1f}%" for n, v in x["judges"].items())
        extra = f" | held per content {r['held'][kind][0]:.2f} (max {r['held'][kind][1]})" if kind in r["held"] else ""
        print(f"{kind:11s} worst {100 * x['style']:.1f}% / {100 * x['content']:.1f}% | {cells} | "
              f"refused {x['refused']}{extra} | {x['seconds_per_transfer']:.3f} s per transfer")
    for kind in r["kinds"][1:]:
        gaps = [max(abs(r["native"]["judges"][n][k] - r[kind]["judges"][n][k]) for k in ("style", "content"))
                for n in r["judges"]]
        print(f"{kind}: largest native - foreign difference of any judge {100 * max(gaps):.1f} points; "
              f"refused in one version only {r['refused_by_one_only'][kind]}")
    if "native-read" in r:
        for kind in r["kinds"][1:]:
            gaps = [max(abs(r["native-read"]["judges"][n][k] - r[kind]["judges"][n][k]) for k in ("style", "content"))
                    for n in r["judges"]]
            print(f"{kind}: largest difference of any judge, native read back as it is: {100 * max(gaps):.1f} points")
