"""The panel's part of ``report.md`` and of the summary: the worst judge first, then every judge,
per strength and per target style, for the checkpoint and for the no-flow baseline."""
from __future__ import annotations

from .ceiling import NAME as CEILING
from .fmt import pct, table

WORST = "**worst judge**"


def summary_rows(panel: dict) -> list[tuple[str, str]]:
    """(metric, value) pairs of the headline: the worst judge per strength, model and baseline."""
    out = []
    for key, label in (("headline", "checkpoint"), ("whole_clip_headline", "whole-clip rule"),
                       ("no_flow_headline", "no-flow baseline"),
                       ("ceiling_headline", "ceiling of the invariants")):
        for h in panel.get(key, []):
            out.append((f"{label}, strength {h['strength']:g}: worst judge's style / content kept ({panel['split']})",
                        f"{pct(h['style'])} ({h['style_judge']}) / {pct(h['content'])} ({h['content_judge']})"))
    return out


def markdown(panel: dict) -> list[str]:
    """The panel section of ``report.md``."""
    lines = ["", "## Panel of judges", "",
             f"Split scored: **{panel['split']}**. Every judge was trained on the real clips of the training split "
             "only (no validation or test file, no model output); none of them is the critic that training "
             "optimises against. A transfer's style counts as far as the worst judge agrees; the worst judge is "
             "taken separately for style and for content, per strength and per target style.", ""]
    lines += _judges_md(panel["judges"])
    models = [("checkpoint", panel["model"])]
    if "whole_clip" in panel:
        models.append(("whole-clip rule: the flow, AdaIN to whole-clip statistics", panel["whole_clip"]))
    if "no_flow" in panel:
        models.append(("no flow: AdaIN on the input features (baseline)", panel["no_flow"]))
    if "ceiling" in panel:
        models.append((CEILING, panel["ceiling"]))
    lines += ["", "### Style / content kept, per judge", ""] + _overview(panel["judges"], models)
    if "ceiling" in panel:
        lines += ["", f"The ceiling row ({panel['ceiling_pairs']} pairs of the split that have another clip of the "
                  "target style with the content's action) is the best any output that keeps the content's timing, "
                  "root path and foot contacts could score: that real clip's joint rotations, time-warped onto the "
                  "content's frames, on the content's root path and heading, feet locked "
                  "(`msxfer/evaluation/ceiling.py`). Read a transfer's figures against it."]
    if panel.get("ceiling_share"):
        lines += ["", "### Style as a share of the ceiling", "",
                  "On the ceiling's pairs whose target is not the content's own style, at strength 1: each judge's "
                  "style figure for the model over its figure for the ceiling row (model / ceiling), and per target "
                  "style the worst judge's share.", ""] + _shares(panel["judges"], panel["ceiling_share"])
    lines += ["", "### Style per target style", "",
              "Share of the transfers to each target style that the judge reads as that style.", ""]
    lines += _per_style(panel["judges"], models)
    return lines


def _judges_md(judges: list[dict]) -> list[str]:
    rows = []
    for j in judges:
        r = j["real_clips"]
        rows.append([f"`{j['name']}`", j["description"], f"{pct(r['style_accuracy'])} / {pct(r['content_accuracy'])}",
                     f"{pct(j['copy_content']['style_accuracy'])} / {pct(j['copy_content']['content_kept'])}",
                     f"{j['status']}, {j['trained'].get('clips')} clips"])
    return table(["judge", "what it sees and why", "real clips: style / content",
                  "copy the content: style / content", "training"], rows)


def _overview(judges: list[dict], models: list[tuple[str, list[dict]]]) -> list[str]:
    names = [j["name"] for j in judges]
    head = ["model", "strength"] + [f"`{n}`" for n in names] + [WORST, "mean style"]
    rows = []
    for label, tables in models:
        for t in tables:
            cells = [f"{pct(t['judges'][n]['style_accuracy'])} / {pct(t['judges'][n]['content_kept'])}" for n in names]
            w = t["worst"]
            cells.append(f"**{pct(w['style_accuracy']['value'])} / {pct(w['content_kept']['value'])}**")
            rows.append([label, f"{t['strength']:g}"] + cells + [pct(t["mean_style_accuracy"])])
    return table(head, rows)


def _per_style(judges: list[dict], models: list[tuple[str, list[dict]]]) -> list[str]:
    names = [j["name"] for j in judges]
    styles = list(models[0][1][0]["worst"]["per_target_style"]) if models[0][1] else []
    rows = []
    for label, tables in models:
        for t in tables:
            for n in names:
                per = t["judges"][n]["per_target_style"]
                rows.append([label, f"{t['strength']:g}", f"`{n}`"] + [pct(per[s]) for s in styles])
            worst = t["worst"]["per_target_style"]
            rows.append([label, f"{t['strength']:g}", WORST] + [f"**{pct(worst[s]['value'])}**" for s in styles])
    return table(["model", "strength", "judge"] + styles, rows)


def _shares(judges: list[dict], shares: dict) -> list[str]:
    names = [j["name"] for j in judges]
    styles = sorted({s for v in shares.values() for s in v["per_target_style"]})
    rows = []
    for label, v in shares.items():
        cells = [f"{pct(v['judges'][n]['share'])} ({pct(v['judges'][n]['model'])} / {pct(v['judges'][n]['ceiling'])})"
                 for n in names]
        per = [pct(v["per_target_style"][s]["value"]) for s in styles]
        rows.append([label, str(v["pairs"])] + cells + [f"**{pct(v['worst']['value'])}**"] + per)
    return table(["model", "pairs"] + [f"`{n}`" for n in names] + [WORST] + styles, rows)
