"""Writing an evaluation: ``report.json``, ``report.md`` (tables, the pngs inline), ``transfers.tsv``,
and the rich summary table for the terminal. Every file appears whole or not at all."""
from __future__ import annotations

import json
import math
from pathlib import Path

from ..bvh import atomic_write_text
from . import panel_md
from .fmt import num, pct, table as _table  # noqa: F401 (pct, num: also here)

TSV_COLUMNS = ("model", "content", "content_style", "content_label", "target", "style_clip", "strength", "frames_ok",
               "bvh_roundtrip", "bone_error", "quat_error", "slide_content", "slide_output", "contact_share", "jerk_content", "jerk_output",
               "style_dist_content", "style_dist_output", "judge_style", "style_hit", "judge_content", "content_hit", "refused")


def write(out: Path, result: dict, rows: list[dict]) -> None:
    """Write the report files of ``result`` and the per-transfer ``rows`` into folder ``out``."""
    atomic_write_text(out / "transfers.tsv", _tsv(rows))
    atomic_write_text(out / "report.md", markdown(result))
    atomic_write_text(out / "report.json", json.dumps(json_safe(result), indent=2) + "\n")


def json_safe(x):
    """A copy that strict JSON can hold: NaN and infinity become null, numpy scalars plain numbers."""
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if hasattr(x, "item"):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _tsv(rows: list[dict]) -> str:
    """One line per transfer: the fixed columns, then each panel judge's style and content verdict."""
    judges = list(rows[0].get("panel", {})) if rows else []
    extra = [f"{kind}:{j}" for j in judges for kind in ("style", "content")]
    lines = ["\t".join(TSV_COLUMNS + tuple(extra))]
    for r in rows:
        verdicts = [r["panel"][j][kind] for j in judges for kind in ("style", "content")]
        lines.append("\t".join(_cell(v) for v in [r.get(c) for c in TSV_COLUMNS] + verdicts))
    return "\n".join(lines) + "\n"


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def summary_rows(result: dict) -> list[tuple[str, str]]:
    """The headline figures as (metric, value) pairs, for the terminal and the report."""
    j, t, s, cc = result["judge"], result["transfer"], result["style_separation"], result["content_consistency"]
    out = panel_md.summary_rows(result["panel"]) + [("conv-net judge ceiling: style / content (real clips)",
            f"{pct(j['style_accuracy'])} / {pct(j['content_accuracy'])}"),
           ("style separation: silhouette / Calinski-Harabasz",
            f"{num(s['latent']['silhouette'])} / {num(s['latent']['calinski_harabasz'])}"),
           ("frame-count consistency", pct(t["frame_count_consistency"])),
           ("identity error (max, file units)", num(t["identity_error_max"])),
           ("bone-length error (max) / quaternion-norm error (max)",
            f"{num(t['bone_length_error_max'])} / {num(t['quat_norm_error_max'])}"),
           ("copy-the-content baseline: style / content kept",
            f"{pct(t['baseline']['style_accuracy'])} / {pct(t['baseline']['content_kept'])}")]
    for p in t["per_strength"]:
        out.append((f"strength {p['strength']:g}: conv-net judge's style accuracy / content kept",
                    f"{pct(p['style_accuracy'])} / {pct(p['content_kept'])}"))
        out.append((f"strength {p['strength']:g}: refused as implausible (no file written; a miss for every judge)",
                    pct(p.get("refused"))))
    top = max(t["per_strength"], key=lambda p: p["strength"], default=None)
    if top is not None:
        lock = "on" if t.get("foot_lock", True) else "off"
        out.append((f"foot sliding at strength {top['strength']:g}: output / content (foot lock {lock})",
                    f"{num(top['foot_slide_output'])} / {num(top['foot_slide_content'])}"))
    out.append(("content consistency: same / different / all",
                f"{num(cc['same_content'])} / {num(cc['different_content'])} / {num(cc['all'])}"))
    out.append(("run time (s)", num(result["seconds"]["total"], 4)))
    return out


def rich_table(result: dict):
    """A ``rich`` table of ``summary_rows``."""
    from rich.table import Table

    table = Table(title=f"msxfer evaluate: {Path(result['checkpoint']['path']).name} "
                        f"(step {result['checkpoint']['step']}) on {result['data']['test_clips']} test clips")
    table.add_column("metric")
    table.add_column("value", justify="right")
    for k, v in summary_rows(result):
        table.add_row(k, v)
    return table


def markdown(result: dict) -> str:
    """``report.md``: the summary, then one section per measurement, the figures inline."""
    ck, d = result["checkpoint"], result["data"]
    lines = [f"# Evaluation of `{Path(ck['path']).name}`", "",
             f"Checkpoint `{ck['path']}` (step {ck['step']}, {ck['flow_steps']} flow steps, {ck['fps']:g} fps, "
             f"held-out styles: {', '.join(ck['holdout_styles']) or 'none'}); data `{d['folder']}`: "
             f"{d['test_clips']} {d.get('evaluated_split', 'test')} clips ({d['split']}), styles {', '.join(d['styles'])}; "
             f"msxfer {result['msxfer_version']}.", "", "## Summary", ""]
    lines += _table(["metric", "value"], [list(r) for r in summary_rows(result)])
    lines += panel_md.markdown(result["panel"])
    lines += _judge_md(result["judge"]) + _separation_md(result) + _transfer_md(result["transfer"])
    lines += _cc_md(result["content_consistency"]) + _curves_md(result["figures"]) + _timing_md(result)
    return "\n".join(lines) + "\n"


def _judge_md(j: dict) -> list[str]:
    lines = ["", "## Judge", "",
             "Independent classifiers of style and of content (root-local joint positions / skeleton height "
             "and their velocities, 30 fps, 32-frame windows, stride 8, a 1D conv net; a clip's prediction is "
             "the mean of its windows' logits), trained on the training split's real clips only, "
             f"cached in `{j['cache']}` ({j['status']}; fingerprint {j['fingerprint']}; "
             f"{j['trained'].get('clips')} clips, {j['trained'].get('seconds')} s to train).", "",
             f"Ceiling on the real clips of the evaluated split: style **{pct(j['style_accuracy'])}**, "
             f"content **{pct(j['content_accuracy'])}**.", ""]
    per = j["style_accuracy_per_style"]
    return lines + _table(list(per), [[pct(v) for v in per.values()]])


def _separation_md(result: dict) -> list[str]:
    s = result["style_separation"]
    kinds = [("latent concat(mean, std)", s["latent"]), ("input features (reference)", s["input_features"])]
    if "style_offsets" in s:
        kinds.insert(1, ("estimated style offsets a(f) (what a transfer moves)", s["style_offsets"]))
    w = s.get("latent_windows")
    if w:
        kinds.insert(1, (f"latent concat(mean, std) per {w['window_frames']}-frame window, {w['hop_frames']} apart ({w['points']})", w))
    rows = [[name, num(v["silhouette"]), num(v["calinski_harabasz"], 4)] for name, v in kinds]
    return (["", "## Style separation", "",
             f"Per test clip, `f = concat(mean, std)` of its latent (`pipeline.encode_motion` over the whole clip at "
             f"the model's fps), by style label ({s['clips']} clips). Higher is better for both. The per-window "
             "row computes the same over every training-length window of the clips' latents, overlapping: "
             "near-duplicate windows of one clip raise the silhouette, and Calinski-Harabasz grows with the "
             "number of points, so compare figures only over the same kind of points.", ""]
            + _table(["features", "silhouette", "Calinski-Harabasz"], rows)
            + ["", f"![t-SNE]({result['figures']['tsne']})"])


def _transfer_md(t: dict) -> list[str]:
    lines = ["", "## Transfer matrix", "",
             f"{t['contents']} contents x {t['styles']} target styles, the style taken from a test clip of that "
             f"style with a different content id (seeded choice): {t['transfers']} transfers in all strengths.", "",
             f"- frame-count consistency: {pct(t['frame_count_consistency'])}; BVH round trip at the top strength "
             f"(header, frame count, frame time as written): {pct(t['bvh_roundtrip'])}",
             "- identity error (own style onto itself, max joint world-position error): "
             f"{num(t['identity_error_max'])}",
             "- bone-length error (max, offsets and per-frame joint-parent distances): "
             f"{num(t['bone_length_error_max'])}",
             f"- quaternion-norm error (max): {num(t['quat_norm_error_max'])}",
             f"- copy-the-content baseline: style accuracy {pct(t['baseline']['style_accuracy'])}, "
             f"content kept {pct(t['baseline']['content_kept'])}", ""]
    head = ["strength", "refused", "style acc.", "style acc. (other styles)", "content kept",
            "style dist. output -> target", "content -> target", "foot slide output", "content",
            "jerk output / content"]
    rows = [[f"{p['strength']:g}", pct(p.get("refused")), pct(p["style_accuracy"]), pct(p["style_accuracy_other_styles"]),
             pct(p["content_kept"]), num(p["style_dist_output"]), num(p["style_dist_content"]),
             num(p["foot_slide_output"]), num(p["foot_slide_content"]), num(p.get("jerk_ratio"))]
            for p in t["per_strength"]]
    lines += _table(head, rows)
    lines += ["", "Foot sliding: mean horizontal speed (file units / s) of the foot and toe joints over the "
              "content's contact frames (foot lower than 5% of the skeleton's height above its lowest point "
              "and slower than 0.5 heights / s), in the output and in the content. "
              + ("Foot lock on (as `transfer` does by default): the feet follow the content's during its "
                 "contacts." if t.get("foot_lock", True) else "Foot lock off (`--no-foot-lock`): the model's "
                 "output as it is."), "",
              "Jerk: the mean magnitude of the third time derivative of the joints' world positions, output "
              "over content, averaged over the transfers (1 = no jitter added; `metrics.jerk`).", "",
              "Style accuracy per target style at the top strength:", ""]
    per = t["per_target_style"]
    return lines + _table(list(per), [[pct(v) for v in per.values()]])


def _cc_md(cc: dict) -> list[str]:
    rows = [["same content (incl. itself)", num(cc["same_content"], 4), str(cc["pairs_same"])],
            ["different content", num(cc["different_content"], 4), str(cc["pairs_different"])],
            ["all", num(cc["all"], 4), str(cc["pairs_same"] + cc["pairs_different"])]]
    return (["", "## Content consistency (MoST)", "",
             "Following MoST's `evaluation_CC.py`: every ordered pair of test clips with the same style, a clip "
             f"with itself included; transfer (content a, style b) at strength {cc['strength']:g}; root-local joint "
             "positions (root x/z removed, facing +Z, height kept) of output vs content; per pair the sum over "
             "joints of the L2 distance averaged over frames; mean over pairs. Lower is better.", "",
             f"Options: {cc['fps']:g} fps, the first {cc['max_frames']} frames, {cc['joints']}, {cc['units']}; "
             f"skeleton height {num(cc['scale'])} file units.", ""]
            + _table(["style clip", "content consistency", "pairs"], rows))


def _curves_md(fig: dict) -> list[str]:
    lines = ["", "## What changed", ""]
    for c in fig["curves"]:
        lines += [f"Content `{c['content']}` with the style of `{c['style_clip']}` ({c['target']}): "
                  f"{', '.join(c['curves'])} over time (grey: content, red: output).", "",
                  f"![{c['content']}]({c['file']})", ""]
        if c.get("sheet"):
            lines += ["Contact sheet (every 4th preview frame; content, output, style clip):", "",
                      f"![sheet {c['content']}]({c['sheet']})", ""]
    return lines


def _timing_md(result: dict) -> list[str]:
    return ["## Run time", ""] + _table(["phase", "seconds"], [[k, f"{v:g}"] for k, v in result["seconds"].items()])
