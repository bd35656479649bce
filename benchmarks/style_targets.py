"""What AdaIN should aim at: the same 448 transfers of ``evaluate`` (56 Xia test contents x 8 styles,
the style from a clip of another content) with different target statistics, scored by the judge.

    python benchmarks/style_targets.py [--checkpoint CKPT] [--data ../shared/data/xia] [--rules ...]

Rules (each at strength 1):
  checkpoint  what ``msxfer transfer`` does with this checkpoint (its style map, or plain AdaIN)
  plain       the style clip's own statistics (the paper)
  oracle      the content's statistics shifted by the labelled offsets A[style] - A[content's style]
  cell        ... by the labelled per-action offsets M[style, action] - M[content's style, action]
              (M: mean f of the training files of that style and action; an upper bound)
  ridge       ... by a(f_style) - a(f_content), a = ridge regression of A[style] on f
  logistic    ... a = style probabilities of a logistic regression, weighting A
  logistic-action  ... the per-action offsets M, weighted by estimated style and action
              probabilities (what checkpoints use)
Offsets and estimators are fitted here on the whole training files' latent statistics. A transfer
refused as implausible is a miss, as in ``evaluate``.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from common import parser, single_thread, split_and_checkpoint, style_pairs, training_reader
from msxfer import features as feat
from msxfer.bvh import read_bvh
from msxfer.evaluation import transfers as T
from msxfer.judge import JudgeConfig, judge_path, load_or_train
from msxfer.style_offsets import fit_offsets, fit_style_map, split_vector, stat_vector
from msxfer.pipeline import StyleStats, min_frames, style_from_motions

RULES = ("checkpoint", "plain", "oracle", "cell", "ridge", "logistic", "logistic-action")


def main() -> None:
    ap = parser(__doc__, data=True, checkpoint=True)
    ap.add_argument("--rules", default=",".join(RULES), help="comma-separated rules (default: all)")
    args = ap.parse_args()
    single_thread()
    t0 = time.time()
    split, ck = split_and_checkpoint(args.data, "test", args.checkpoint)
    names = sorted({it.style for it in split.train})
    contents = sorted({it.content for it in split.train})
    train = []
    for it in split.train:
        m = read_bvh(it.path)
        if feat.resample(m, ck.fps).n_frames >= min_frames(ck):
            st = style_from_motions([(m, it.path.name)], ck)
            train.append((names.index(it.style), contents.index(it.content), st.mean, st.std))
    s_lab = np.array([t[0] for t in train])
    c_lab = np.array([t[1] for t in train])
    mean, std = np.stack([t[2] for t in train]), np.stack([t[3] for t in train])
    f = stat_vector(mean, std)
    A = fit_offsets(f, s_lab, c_lab, len(names))
    additive = fit_style_map(mean, std, s_lab, c_lab, names)  # no action labels: additive offsets
    per_action = fit_style_map(mean, std, s_lab, c_lab, names, contents)
    fc = f - f.mean(0)
    cov = fc.T @ fc / len(f)
    W = np.linalg.solve(cov + 1e-2 * np.trace(cov) / len(cov) * np.eye(len(cov)), fc.T @ (A[s_lab] - A[s_lab].mean(0)) / len(f))
    cell = {(s, c): f[(s_lab == s) & (c_lab == c)].mean(0) for s in range(len(names)) for c in range(len(contents))
            if ((s_lab == s) & (c_lab == c)).any()}
    ridge = lambda v: (v - f.mean(0)) @ W + A[s_lab].mean(0)  # noqa: E731
    print(f"{len(train)} training files, {time.time() - t0:.0f} s", file=sys.stderr)

    judge, _ = load_or_train(judge_path(ck.path, split.train), split.train, training_reader(split),
                             JudgeConfig(), lambda m: print(m, file=sys.stderr))
    clips = [c for c in split.test if feat.resample(c.motion, ck.fps).n_frames >= min_frames(ck)]
    stats = T.clip_stats(clips, ck)
    pick, styles = style_pairs(clips, 0)
    print(f"checkpoint {ck.path} (step {ck.step}, style map: {'yes' if ck.style_map else 'no'})")
    print("| rule | style | content kept | refused |\n|---|---|---|---|")
    for rule in args.rules.split(","):
        outs, refused, target, label = [], [], [], []
        for i, c in enumerate(clips):
            f_c = stat_vector(stats[i].mean, stats[i].std)
            for s in styles:
                j = pick[(i, s)]
                f_s = stat_vector(stats[j].mean, stats[j].std)
                if rule == "checkpoint":
                    style = stats[j]
                elif rule == "plain":
                    style = StyleStats(stats[j].mean, stats[j].std, "plain")
                else:
                    if rule == "oracle":
                        d = A[names.index(s)] - A[names.index(c.style)]
                    elif rule == "cell":
                        k = contents.index(c.content)
                        a, b = (names.index(s), k), (names.index(c.style), k)
                        d = cell[a] - cell[b] if a in cell and b in cell else A[a[0]] - A[b[0]]
                    elif rule == "ridge":
                        d = ridge(f_s) - ridge(f_c)
                    elif rule in ("logistic", "logistic-action"):
                        sm = additive if rule == "logistic" else per_action
                        aim = sm.target(stats[i].mean, stats[i].std, sm.weights(stats[j].mean, stats[j].std))
                        d = stat_vector(*aim) - f_c
                    else:
                        raise SystemExit(f"unknown rule {rule!r}; expected one of {', '.join(RULES)}")
                    style = StyleStats(*split_vector(f_c + d), rule)
                out, no = T.transfer_or_refusal(c.motion, style, ck, 1.0, c.name, True)
                outs.append(out)
                refused.append(no)
                target.append(s)
                label.append(c.content)
        ps, pc = judge.predict(outs)
        sa = np.mean([p == t and not no for p, t, no in zip(ps, target, refused)])
        ca = np.mean([p == t and not no for p, t, no in zip(pc, label, refused)])
        print(f"| {rule} | {sa:.1%} | {ca:.1%} | {sum(refused)} |", flush=True)
    print(f"({time.time() - t0:.0f} s)", file=sys.stderr)


if __name__ == "__main__":
    main()
