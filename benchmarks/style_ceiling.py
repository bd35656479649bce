"""How much style the invariants leave room for: the panel's reading of the best a transfer could do.

    python benchmarks/style_ceiling.py [--data ../shared/data/xia] [--split validation]

Prints, per judge of the panel and per target style, the share read as the target style of
  real      the real clips of the target style with the content's action (each judge's own ceiling);
  ceiling   those clips' rotations time-warped onto the content's frames, root path, heading and
            foot contacts (``msxfer.evaluation.ceiling``): the best output that keeps the invariants.
``msxfer evaluate`` reports the ceiling row too; this is the quick look (about 30 s).
"""
from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from msxfer.checkpoint import load_checkpoint  # noqa: E402
from msxfer.evaluation import ceiling  # noqa: E402
from msxfer.evaluation.dataset import load_split  # noqa: E402
from msxfer.evaluation.panel import build_panel  # noqa: E402
from msxfer.judge import JudgeConfig, judge_path  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "xia"))
    ap.add_argument("--split", default="validation")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    ck = load_checkpoint(None)
    split = load_split(Path(args.data), split=args.split)
    members = build_panel(split, judge_path(ck.path, split.train), JudgeConfig(), lambda: None, lambda s: None)
    clips = split.test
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


if __name__ == "__main__":
    main()
