"""The plausibility check read on every frame against every ``CHECK_FPS``-th second (a 120 fps take
every second frame): the decisions and figures of both, on every Xia content x target style of a split.

    python benchmarks/check_sampling.py [--split validation|test]

Style clips are chosen as ``evaluate`` does (another content of that style); outputs are the
model's, foot lock on, unchecked (``finish(..., check=False)``), at strengths 1, 1.5 and 2. About
20 s per split on one core.
"""
from __future__ import annotations

from common import XIA, parser, single_thread, split_and_checkpoint, style_pairs
from msxfer import pipeline as P
from msxfer.rig import plausible as PL


def measure(which: str = "validation", strengths=(1.0, 1.5, 2.0)) -> list[dict]:
    split, ck = split_and_checkpoint(XIA, which)
    clips = split.test
    pick, styles = style_pairs(clips)
    stats, rows, sampled_fps = {}, [], PL.CHECK_FPS
    for strength in strengths:
        row = dict(strength=strength, transfers=0, refused_every_frame=0, refused_sampled=0, differ=0,
                   largest={k: 0.0 for k in ("lean_max", "leg_max", "sink")})
        for i, clip in enumerate(clips):
            item = P.prepare(clip.motion, ck, clip.name)
            for s in styles:
                j = pick[(i, s)]
                if j not in stats:
                    stats[j] = P.style_from_motions([(clips[j].motion, clips[j].name)], ck)
            outs = [P.finish(item, P.stylize([item], stats[pick[(i, s)]], ck, strength)[0], ck, True, check=False)
                    for s in styles]
            roles, axes = P.rest_roles(item.content.skeleton)
            verdicts, figures = [], []
            for fps in (float("inf"), sampled_fps):
                PL.CHECK_FPS = fps
                verdicts.append([v is not None for v in P.implausible_many([item] * len(outs), outs)])
                figures.append(PL.plausibility_many([(item.content, o) for o in outs], roles, axes))
            PL.CHECK_FPS = sampled_fps
            for a, b in zip(*figures):
                for k in row["largest"]:
                    row["largest"][k] = max(row["largest"][k], abs(a[k] - b[k]))
            row["transfers"] += len(outs)
            row["refused_every_frame"] += sum(verdicts[0])
            row["refused_sampled"] += sum(verdicts[1])
            row["differ"] += sum(a != b for a, b in zip(*verdicts))
        rows.append(row)
    return rows


if __name__ == "__main__":
    which = parser(__doc__, split="validation").parse_args().split
    single_thread()
    for r in measure(which):
        big = ", ".join(f"{k} {v:.3g}" for k, v in r["largest"].items())
        print(f"{which}, strength {r['strength']:g}: {r['transfers']} transfers, refused {r['refused_every_frame']} "
              f"reading every frame and {r['refused_sampled']} at {PL.CHECK_FPS:g} fps, {r['differ']} decisions "
              f"differ; largest figure difference: {big}")
