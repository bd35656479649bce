"""The panel's figures: per judge, per strength and per target style, and the worst judge of each.

Pure functions of the transfer matrix's rows (``row["panel"][judge]``: that judge's verdict) and of
the judges; the worst judge is the minimum over the panel, taken separately for style and for
content (the judge that is hardest to convince of the style need not be the one that loses most
contents), and per target style as well.
"""
from __future__ import annotations

import numpy as np

from .dataset import Clip


def frac(values) -> float | None:
    """Mean of the booleans that are not None; None when there are none."""
    v = [x for x in values if x is not None]
    return float(np.mean(v)) if v else None


def _worst(scores: dict[str, float | None]) -> dict:
    """``{"value": min, "judge": its name}`` over the judges that have a figure."""
    known = {k: v for k, v in scores.items() if v is not None}
    if not known:
        return dict(value=None, judge=None)
    name = min(known, key=known.get)
    return dict(value=known[name], judge=name)


def strength_table(rows: list[dict], judges: list[str], strength: float) -> dict:
    """One strength: every judge's style accuracy, content kept and accuracy per target style
    (all contents, and other-style contents only), and the worst judge of each."""
    sel = [r for r in rows if r["strength"] == strength]
    targets = sorted({r["target"] for r in sel})
    per_judge = {}
    for j in judges:
        per_judge[j] = dict(
            style_accuracy=frac([r["panel"][j]["style_hit"] for r in sel]),
            style_accuracy_other_styles=frac([r["panel"][j]["style_hit"] for r in sel
                                              if r["target"] != r["content_style"]]),
            content_kept=frac([r["panel"][j]["content_hit"] for r in sel]),
            per_target_style={s: frac([r["panel"][j]["style_hit"] for r in sel if r["target"] == s]) for s in targets})
    worst = dict(style_accuracy=_worst({j: v["style_accuracy"] for j, v in per_judge.items()}),
                 content_kept=_worst({j: v["content_kept"] for j, v in per_judge.items()}),
                 per_target_style={s: _worst({j: v["per_target_style"][s] for j, v in per_judge.items()})
                                   for s in targets})
    mean = frac([v["style_accuracy"] for v in per_judge.values()])
    return dict(strength=strength, transfers=len(sel), judges=per_judge, worst=worst, mean_style_accuracy=mean)


def panel_tables(rows: list[dict], judges: list[str], strengths: tuple[float, ...]) -> list[dict]:
    """``strength_table`` at every strength, in order."""
    return [strength_table(rows, judges, a) for a in strengths]


def ceiling(member, clips: list[Clip]) -> dict:
    """A judge's accuracy on real clips of the evaluated split: the most a transfer can be credited
    with by it (style, content, style per style)."""
    pred_s, pred_c = member.judge.predict([c.motion for c in clips])
    styles = sorted({c.style for c in clips})
    known = [(p, c.content) for p, c in zip(pred_c or [], clips) if c.content in member.judge.content_names]
    return dict(style_accuracy=frac([p == c.style for p, c in zip(pred_s, clips)]),
                content_accuracy=frac([p == t for p, t in known]),
                per_style={s: frac([p == s for p, c in zip(pred_s, clips) if c.style == s]) for s in styles},
                unknown_styles=sorted(set(styles) - set(member.judge.style_names)))


def copy_scores(member, clips: list[Clip]) -> dict:
    """'Copy the content' (no transfer) scored by one judge against every target style."""
    styles = sorted({c.style for c in clips})
    pred_s, pred_c = member.judge.predict([c.motion for c in clips])
    kept = [p == c.content for p, c in zip(pred_c or [], clips) if c.content in member.judge.content_names]
    return dict(style_accuracy=frac([p == s for p in pred_s for s in styles]), content_kept=frac(kept))


def headline(tables: list[dict]) -> list[dict]:
    """Per strength: the worst judge's style and content, the figures a report leads with."""
    return [dict(strength=t["strength"], style=t["worst"]["style_accuracy"]["value"],
                 style_judge=t["worst"]["style_accuracy"]["judge"], content=t["worst"]["content_kept"]["value"],
                 content_judge=t["worst"]["content_kept"]["judge"], mean_style=t["mean_style_accuracy"])
            for t in tables]


def ceiling_share(rows: list[dict], ceiling_rows: list[dict], judges: list[str], strength: float = 1.0) -> dict:
    """A model's style figures as a share of the ceiling row's, on the ceiling's own (content,
    target) pairs and the model's transfers at ``strength``, over the pairs whose target is not the
    content's own style: per judge (``model / ceiling``, with both figures), and per target style
    the worst judge's share. A share of 1 is the style of a real performance on the content's timing."""
    mine = {(r["content"], r["target"]): r for r in rows if r["strength"] == strength}
    pairs = [(c, mine[(c["content"], c["target"])]) for c in ceiling_rows
             if (c["content"], c["target"]) in mine and c["target"] != c["content_style"]]
    out: dict = dict(pairs=len(pairs), strength=strength, judges={}, per_target_style={})
    for j in judges:
        top, got = frac([c["panel"][j]["style_hit"] for c, _ in pairs]), frac([r["panel"][j]["style_hit"] for _, r in pairs])
        out["judges"][j] = dict(model=got, ceiling=top, share=(got / top) if top else None)
    for s in sorted({c["target"] for c, _ in pairs}):
        sel = [(c, r) for c, r in pairs if c["target"] == s]
        shares = {}
        for j in judges:
            top = frac([c["panel"][j]["style_hit"] for c, _ in sel])
            got = frac([r["panel"][j]["style_hit"] for _, r in sel])
            shares[j] = (got / top) if top else None
        out["per_target_style"][s] = _worst(shares)
    out["worst"] = _worst({j: v["share"] for j, v in out["judges"].items()})
    return out
