"""How much style the invariants leave room for: the panel's reading of the best a transfer could do.

    python benchmarks/style_ceiling.py [--data ../shared/data/xia] [--split validation]

Prints, per judge of the panel and per target style, the share read as the target style of
  real      the real clips of the target style with the content's action (each judge's own ceiling);
  ceiling   those clips' rotations time-warped onto the content's frames, root path, heading and
            foot contacts (``msxfer.evaluation.ceiling``): the best output that keeps the invariants.
``msxfer evaluate`` reports the ceiling row too; this is the quick look (about 30 s).

    python benchmarks/style_ceiling.py --best N [--split validation]

The loosest bound, to say how far above the ceiling any transfer could read: each (content, target
style) gets up to N real clips of the style with the content's action (the longest, from the training
files and the split, the content itself excluded), each put on the content's timing, path and steps
as above, and a judge counts the pair as the target style if *any* of them reads so to it. The best
clip is chosen by each judge separately, with the judge itself as the oracle, so no transfer rule can
read higher on average than this (``one output, every judge``: the pairs for which one of the outputs
reads as the target to all judges at once). The judges were trained on the training clips, so their
candidates read more typical than a new performance would: this errs upwards.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from common import panel, parser, split_and_checkpoint
from msxfer.bvh import read_bvh
from msxfer.evaluation import ceiling


def main() -> None:
    ap = parser(__doc__, data=True, split="validation")
    ap.add_argument("--best", type=int, default=0, help="the loosest bound: the best of up to N clips per pair")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    split, ck = split_and_checkpoint(args.data, args.split)
    members = panel(split, ck)
    clips = split.test
    if args.best:
        return best_of(split, members, args.best)
    todo = ceiling.pairs(clips)
    styles = sorted({c.style for c in clips})
    print(f"{len(todo)} (content, style) pairs of {len(clips) * len(styles)} have another {args.split} clip of the "
          "style with the content's action")
    made = {"real": [clips[j].motion for _, _, j in todo],
            "ceiling": [ceiling.oracle(clips[i].motion, clips[j].motion) for i, _, j in todo]}
    target = np.array([s for _, s, _ in todo])
    for name, outs in made.items():
        worst, per = 1.0, {s: 1.0 for s in styles}
        cells = []
        worst_c = 1.0
        for m in members:
            ps, pc = m.judge.predict(outs)
            hit = np.array(ps) == target
            kept = np.mean([p == clips[i].content for p, (i, _, _) in zip(pc, todo)]) if pc is not None else np.nan
            worst, worst_c = min(worst, hit.mean()), min(worst_c, kept)
            per = {s: min(per[s], hit[target == s].mean()) for s in styles}
            cells.append(f"{m.name} {hit.mean():.1%} / {kept:.1%}")
        print(f"{name:8s} worst {worst:.1%} / {worst_c:.1%} (style / the content's action) | " + " | ".join(cells))
        print("         worst per style: " + " ".join(f"{s} {v:.0%}" for s, v in per.items()))


def best_of(split, members, n: int) -> None:
    """Per judge, the share of (content, target style) pairs of which one of up to ``n`` real clips of
    the style and the content's action, on the content's timing, path and steps, reads as the target."""
    clips = split.test
    styles = sorted({c.style for c in clips})
    pool = [(c.style, c.content, c.name, c.motion) for c in clips]
    pool += [(it.style, it.content, it.path.name, it.path) for it in split.train]  # read when needed
    motions: dict = {}

    def get(k):
        source = pool[k][3]
        if isinstance(source, Path):
            if k not in motions:
                motions[k] = read_bvh(source)
            return motions[k]
        return source
    hits = {m.name: [] for m in members}
    every, targets, counts = [], [], []
    for c in clips:
        for s in styles:
            if s == c.style or not c.content:
                continue
            cands = [k for k, (st, ac, name, _) in enumerate(pool) if st == s and ac == c.content and name != c.name]
            if not cands:
                continue
            cands = sorted(cands, key=lambda k: -get(k).n_frames)[:n]
            outs = [ceiling.oracle(c.motion, get(k)) for k in cands]
            reads = np.array([np.array(m.judge.predict(outs)[0]) == s for m in members])  # (judges, cands)
            for m, r in zip(members, reads):
                hits[m.name].append(bool(r.any()))
            every.append(bool(reads.all(0).any()))
            targets.append(s)
            counts.append(len(cands))
    targets = np.array(targets)
    print(f"{len(targets)} (content, other style) pairs of the {split.name} split, "
          f"{np.mean(counts):.1f} candidate clips each (up to {n})")
    shares = {k: np.mean(v) for k, v in hits.items()}
    print("best of the candidates, per judge: " + " | ".join(f"{k} {v:.1%}" for k, v in shares.items())
          + f" | worst {min(shares.values()):.1%} | one output, every judge {np.mean(every):.1%}")
    per = {s: min(np.mean(np.array(v)[targets == s]) for v in hits.values()) for s in styles if (targets == s).any()}
    print("   worst judge per target style: " + " ".join(f"{s} {v:.0%}" for s, v in per.items()))


if __name__ == "__main__":
    main()
