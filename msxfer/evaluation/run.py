"""``evaluate``: one call from a labelled folder and a checkpoint to a report folder."""
from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from ..preview import render
import torch

from .. import __version__
from .. import features as feat
from ..bvh import read_bvh
from ..checkpoint import Checkpoint, load_checkpoint
from ..data import DataError
from ..judge import Judge, JudgeConfig, judge_path
from ..model.adain import style_stats
from ..pipeline import encode_motion, min_frames, onto_checkpoint
from . import ceiling, plots, report, transfers, verdicts
from . import metrics as M
from .baseline import NAME as NO_FLOW, no_flow_checkpoint
from .panel import PANEL, JudgeSpec, build_panel
from .dataset import Clip, Split, load_split

WHOLE_CLIP = "whole-clip rule: the flow, AdaIN to whole-clip statistics"
FORMAT = "msxfer-evaluation"
VERSION = 1


@dataclass(frozen=True)
class EvalConfig:
    """What an evaluation measures and how. ``styles`` restricts the data to some styles."""

    strengths: tuple[float, ...] = (0.5, 1.0, 1.5)
    seed: int = 0
    styles: tuple[str, ...] | None = None
    pattern: str | None = None
    split_column: str | None = None
    cc_fps: float = 60.0
    cc_max_frames: int | None = 200
    judge: JudgeConfig = field(default_factory=JudgeConfig)
    curve_pairs: int = 2
    threads: int = 1  # torch threads while evaluating (restored after): its tensors are small
    foot_lock: bool = True  # as ``msxfer transfer`` does by default
    split: str = "test"  # or "validation": choose on it, touch the test split once
    panel: tuple[JudgeSpec, ...] = PANEL  # beside the conv-net judge
    no_flow_baseline: bool = True  # also score AdaIN on the input features, no flow
    ceiling: bool = True  # also score the invariants' ceiling (``ceiling.rows``)


def evaluate(data_dir: str | Path, out_dir: str | Path, checkpoint: str | Path | None = None,
             config: EvalConfig = EvalConfig(), progress: bool = True) -> dict:
    """Evaluate ``checkpoint`` on the labelled test split of ``data_dir``; write the report to
    ``out_dir`` (``report.json``, ``report.md``, ``transfers.tsv``, pngs) and return ``report.json``'s dict.

    Runs with ``config.threads`` torch threads: one clip at a time gains nothing from more, and on a
    busy machine they only contend (measured: 5 to 28 times slower per transfer with 2 threads on
    2 cores beside two training jobs).
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(config.threads)
    try:
        return _evaluate(Path(data_dir), Path(out_dir), checkpoint, config, progress)
    finally:
        torch.set_num_threads(threads)


def _evaluate(data_dir: Path, out: Path, checkpoint, config: EvalConfig, progress: bool) -> dict:
    log = _logger(progress)
    clock = _Clock()
    _check_strengths(config.strengths)
    split = load_split(data_dir, config.styles, config.pattern, config.split_column, split=config.split)
    ck = load_checkpoint(checkpoint)
    skipped = _drop_short(split, ck, log)
    out.mkdir(parents=True, exist_ok=True)  # before the work, so an unusable folder fails at once
    log(f"evaluate: {len(split.test)} {split.name} clips, {len(split.train)} training files ({split.source})")
    clock.lap("read")
    read = _memo(lambda: _read_all(split, log))
    judged, judged_read = judge_split(split, ck, read)
    if ck.exemplars is not None:
        log(f"evaluate: the judges train on the {len(judged.train)} training files that are not the checkpoint's "
            f"{len(split.train) - len(judged.train)} exemplars")
    members = build_panel(judged, judge_path(ck.path, judged.train, config.judge), config.judge, judged_read, log,
                          config.panel)
    judge = members[0].judge
    clock.lap("judges")
    result = _header(ck, split, config)
    result["data"]["skipped_short"] = skipped
    result["data"]["judge_training_files"] = len(judged.train)
    result["data"]["exemplar_files"] = len(split.train) - len(judged.train)
    result["judge"] = judge_ceiling(judge, split.test, members[0].status, judge_path(ck.path, judged.train, config.judge))
    stats = transfers.clip_stats(split.test, ck)
    result["style_separation"] = style_separation(split.test, stats, ck)
    clock.lap("separation")
    rows = transfers.transfer_matrix(split.test, stats, ck, members, config.strengths, config.seed, progress,
                                     config.foot_lock)
    for r in rows:
        r["model"] = "checkpoint"
    result["transfer"] = summarise(rows, split.test, judge, config.strengths)
    ident = transfers.identity_errors(split.test, stats, ck, config.foot_lock)
    result["transfer"]["identity_error_max"] = float(ident.max())
    result["transfer"]["foot_lock"] = config.foot_lock
    clock.lap("transfer matrix")
    whole_rows = []
    if ck.exemplars is not None:  # today's rule beside the aligned exemplars: the flow, whole-clip statistics
        whole_rows = transfers.transfer_matrix(split.test, stats, replace(ck, exemplars=None), members,
                                               config.strengths, config.seed, progress, config.foot_lock,
                                               desc="whole-clip rule")
        for r in whole_rows:
            r["model"] = WHOLE_CLIP
        clock.lap("whole-clip rule")
    base_rows = _no_flow_rows(split, ck, members, read, config, progress) if config.no_flow_baseline else []
    clock.lap("no-flow baseline")
    top_rows = ceiling.rows(split.test, members) if config.ceiling else []
    result["panel"] = panel_result(members, split, rows, base_rows, config, top_rows, whole_rows)
    clock.lap("ceiling")
    result["content_consistency"] = transfers.content_consistency(
        split.test, stats, ck, config.cc_fps, config.cc_max_frames, progress=progress, foot_lock=config.foot_lock)
    clock.lap("content consistency")
    result["figures"] = _figures(out, split, stats, ck, rows, config)
    clock.lap("figures")
    result["seconds"] = clock.laps | {"total": clock.total}
    report.write(out, result, rows + whole_rows + base_rows + top_rows)
    log(f"evaluate: report in {out} ({clock.total} s)")
    return result


def _check_strengths(strengths: tuple[float, ...]) -> None:
    if not strengths or not all(np.isfinite(a) for a in strengths):
        raise DataError(f"strengths must be finite numbers, got {strengths}")


def _drop_short(split: Split, ck: Checkpoint, log: Callable[[str], None]) -> list[str]:
    """Leave out test clips too short for the model (``transfer`` refuses them); their names."""
    short = [feat.resample(c.motion, ck.fps).n_frames < min_frames(ck) for c in split.test]
    if any(short):
        log(f"evaluate: leaving out {sum(short)} test clip(s) shorter than {min_frames(ck)} model frames")
    names = [c.name for c, s in zip(split.test, short) if s]
    split.test = [c for c, s in zip(split.test, short) if not s]
    if len({c.style for c in split.test}) < 2:
        raise DataError(f"{split.root}: fewer than 2 styles left in the test split after leaving out short clips")
    return names


def judge_split(split: Split, ck: Checkpoint, read: Callable[[], list]) -> tuple[Split, Callable[[], list]]:
    """The split the judges train on, and the reader of its training files: without the files of
    the checkpoint's exemplar bank (a judge recognises a clip it trained on, so exemplars it had
    seen would read as their style better than any new performance), else ``split`` itself."""
    if ck.exemplars is None:
        return split, read
    bank = set(ck.exemplars.files)
    keep = [it.path.name not in bank for it in split.train]
    return (replace(split, train=[it for it, k in zip(split.train, keep) if k]),
            lambda: [m for m, k in zip(read(), keep) if k])


def _memo(fn: Callable[[], list]) -> Callable[[], list]:
    """``fn`` called at most once (the training files are read only if a judge or the baseline needs them)."""
    box: list = []

    def call() -> list:
        if not box:
            box.append(fn())
        return box[0]
    return call


def _no_flow_rows(split: Split, ck: Checkpoint, members: list, read: Callable[[], list], config: EvalConfig,
                  progress: bool) -> list[dict]:
    """The transfer matrix of the no-flow baseline (``baseline.no_flow_checkpoint``), rows marked."""
    base = no_flow_checkpoint(ck, split.train, read() if ck.style_map is not None else None)
    stats = transfers.clip_stats(split.test, base)
    rows = transfers.transfer_matrix(split.test, stats, base, members, config.strengths, config.seed, progress,
                                     config.foot_lock, desc="no-flow baseline")
    for r in rows:
        r["model"] = NO_FLOW
    return rows


def panel_result(members: list, split: Split, rows: list[dict], base_rows: list[dict], config: EvalConfig,
                 ceiling_rows: list[dict] | None = None, whole_rows: list[dict] | None = None) -> dict:
    """``report.json``'s ``panel``: the judges (with their ceilings on real clips of the split), the
    tables of the model, of the no-flow baseline and of the invariants' ceiling (strength 1 only),
    and the worst judge per strength (the headline)."""
    names = [m.name for m in members]
    judges = [dict(name=m.name, description=m.description, status=m.status, cache=m.cache,
                   fingerprint=m.fingerprint, trained=m.info, real_clips=verdicts.ceiling(m, split.test),
                   copy_content=verdicts.copy_scores(m, split.test)) for m in members]
    model = verdicts.panel_tables(rows, names, config.strengths)
    out = dict(split=split.name, judges=judges, model=model, headline=verdicts.headline(model))
    if whole_rows:
        out["whole_clip"] = verdicts.panel_tables(whole_rows, names, config.strengths)
        out["whole_clip_headline"] = verdicts.headline(out["whole_clip"])
    if base_rows:
        out["no_flow"] = verdicts.panel_tables(base_rows, names, config.strengths)
        out["no_flow_headline"] = verdicts.headline(out["no_flow"])
    if ceiling_rows:
        out["ceiling"] = verdicts.panel_tables(ceiling_rows, names, (1.0,))
        out["ceiling_headline"] = verdicts.headline(out["ceiling"])
        out["ceiling_pairs"] = len(ceiling_rows)
        out["ceiling_share"] = {label: verdicts.ceiling_share(r, ceiling_rows, names)
                                for label, r in (("checkpoint", rows), (WHOLE_CLIP, whole_rows or []),
                                                 (NO_FLOW, base_rows)) if r}
    return out


def _read_all(split: Split, log: Callable[[str], None]) -> list:
    log(f"judge: reading {len(split.train)} training files")
    return [read_bvh(it.path) for it in split.train]


def _header(ck: Checkpoint, split: Split, config: EvalConfig) -> dict:
    return {
        "format": FORMAT, "version": VERSION, "msxfer_version": __version__,
        "checkpoint": dict(path=ck.path, step=ck.step, fingerprint=ck.fingerprint, fps=ck.fps,
                           flow_steps=ck.config.steps, holdout_styles=list(ck.extra.get("holdout_styles", []))),
        "data": dict(folder=str(split.root), split=split.source, evaluated_split=split.name,
                     test_clips=len(split.test),
                     training_files=len(split.train), styles=sorted({c.style for c in split.test}),
                     contents=sorted({c.content for c in split.test if c.content})),
        "options": {k: v for k, v in asdict(config).items() if k != "judge"} | {"judge": asdict(config.judge)},
    }


def judge_ceiling(judge: Judge, clips: list[Clip], status: str, path: Path) -> dict:
    """The judge's accuracy on the real test clips: the most a transfer can be credited with."""
    pred_s, pred_c = judge.predict([c.motion for c in clips])
    per_style = {s: float(np.mean([p == s for p, c in zip(pred_s, clips) if c.style == s]))
                 for s in sorted({c.style for c in clips})}
    known = [(p, c.content) for p, c in zip(pred_c or [], clips) if c.content in judge.content_names]
    return dict(cache=str(path), status=status, fingerprint=judge.fingerprint, trained=judge.info,
                style_accuracy=float(np.mean([p == c.style for p, c in zip(pred_s, clips)])),
                content_accuracy=float(np.mean([p == t for p, t in known])) if known else None,
                style_accuracy_per_style=per_style, style_names=judge.style_names,
                content_names=judge.content_names,
                # a test style the judge never saw can never be credited: say so
                unknown_styles=sorted({c.style for c in clips} - set(judge.style_names)))


def style_separation(clips: list[Clip], stats: list, ck: Checkpoint) -> dict:
    """Silhouette and Calinski-Harabasz of the clips' latent ``concat(mean, std)`` by style (the
    paper's measure), the same of the normalised input features (what the flow starts from), and,
    with a style map, of the clips' estimated style offsets."""
    styles = [c.style for c in clips]
    f = np.stack([transfers.style_vector(s) for s in stats])
    g = np.stack([_input_vector(c, ck) for c in clips])
    out = dict(latent=M.separation(f, styles), input_features=M.separation(g, styles), clips=len(clips))
    if ck.style_map is not None:  # the part of f that transfers move: each clip's estimated style offset
        a = np.stack([ck.style_map.offset(s.mean, s.std) for s in stats])
        out["style_offsets"] = M.separation(a, styles)
    windows, labels = window_vectors(clips, ck)
    out["latent_windows"] = M.separation(windows, labels) | dict(points=len(labels), window_frames=ck.window,
                                                                   hop_frames=ck.window // 4)
    return out


def window_vectors(clips: list[Clip], ck: Checkpoint) -> tuple[np.ndarray, list[str]]:
    """``f`` of every training-length window of each clip's latent, a quarter window apart (how
    ``preprocess`` cuts training windows by default; a clip shorter than a window gives one vector),
    with the clip's style: the same measure over many more, overlapping points. The
    Calinski-Harabasz index grows with the number of points, so this shows how far a clip-level
    figure is from one over windows (the paper does not say which it used)."""
    vecs, labels = [], []
    for c in clips:
        z = encode_motion(c.motion, ck, c.name)[0].double()
        per_frame = z.shape[-1] / feat.resample(c.motion, ck.fps).n_frames  # latent frames per model frame
        size = max(1, round(ck.window * per_frame))
        hop = max(1, round(ck.window // 4 * per_frame))
        for i in range(0, max(1, z.shape[-1] - size + 1), hop):
            mean, std = style_stats(z[None, :, i:i + size])
            vecs.append(torch.cat([mean, std], 1).flatten().numpy())
            labels.append(c.style)
    return np.stack(vecs), labels


def _input_vector(clip: Clip, ck: Checkpoint) -> np.ndarray:
    on_ck, _ = onto_checkpoint(clip.motion, ck, clip.name)  # a foreign skeleton's clips too
    x, _, _ = feat.motion_to_features(feat.resample(on_ck, ck.fps), ck.tj)
    x = ck.x_norm.transform(x)
    return np.concatenate([x.mean(-1), x.std(-1)])


def summarise(rows: list[dict], clips: list[Clip], judge: Judge, strengths: tuple[float, ...]) -> dict:
    """Aggregate the matrix rows: invariants over all rows, then one entry per strength."""
    def frac(v):
        v = [x for x in v if x is not None]
        return float(np.mean(v)) if v else None

    top = max(strengths)
    out = dict(transfers=len(rows), contents=len(clips), styles=len({r["target"] for r in rows}),
               frame_count_consistency=frac([r["frames_ok"] for r in rows]),
               bvh_roundtrip=frac([r.get("bvh_roundtrip") for r in rows if r["strength"] == top]),
               bone_length_error_max=max(r["bone_error"] for r in rows),
               quat_norm_error_max=max(r["quat_error"] for r in rows),
               baseline=transfers.copy_baseline(clips, judge), per_strength=[])
    for a in strengths:
        sel = [r for r in rows if r["strength"] == a]
        other = [r for r in sel if r["target"] != r["content_style"]]
        out["per_strength"].append(dict(
            strength=a, refused=frac([r.get("refused", False) for r in sel]),
            style_accuracy=frac([r["style_hit"] for r in sel]),
            style_accuracy_other_styles=frac([r["style_hit"] for r in other]),
            content_kept=frac([r["content_hit"] for r in sel]),
            style_dist_output=float(np.mean([r["style_dist_output"] for r in sel])),
            style_dist_content=float(np.mean([r["style_dist_content"] for r in sel])),
            foot_slide_output=float(np.nanmean([r["slide_output"] for r in sel])),
            foot_slide_content=float(np.nanmean([r["slide_content"] for r in sel])),
            jerk_ratio=float(np.nanmean([r["jerk_output"] / r["jerk_content"] for r in sel]))))
    out["per_target_style"] = {s: frac([r["style_hit"] for r in rows if r["strength"] == top and r["target"] == s])
                               for s in sorted({r["target"] for r in rows})}
    return out


def _figures(out: Path, split: Split, stats: list, ck: Checkpoint, rows: list[dict], config: EvalConfig) -> dict:
    holdout = list(ck.extra.get("holdout_styles", []))
    f = transfers.style_vector
    plots.tsne_png(np.stack([f(s) for s in stats]), [c.style for c in split.test], holdout, out / "tsne.png",
                   config.seed)
    curves = []
    for k, (i, j) in enumerate(_curve_pairs(split.test, rows, config)):
        c, s = split.test[i], split.test[j]
        outm, refused = transfers.transfer_or_refusal(c.motion, stats[j], ck, max(config.strengths), c.name,
                                                      config.foot_lock)
        name = f"curves_{k + 1}.png"
        title = (f"{c.name} ({c.style} {c.content}) -> style of {s.name} ({s.style}), strength {max(config.strengths):g}"
                 + (" (refused as implausible: not written by transfer)" if refused else ""))
        labels = plots.curves_png(c.motion, outm, title, out / name)
        sheet = f"sheet_{k + 1}.png"  # what an animator would look at: content, output, style
        render([c.motion, outm, s.motion], ["content", f"output ({s.style})", f"style clip ({s.style})"],
               out / sheet, size=200, every=4)
        curves.append(dict(file=name, sheet=sheet, content=c.name, style_clip=s.name, target=s.style,
                           curves=labels))
    return dict(tsne="tsne.png", curves=curves)


def _curve_pairs(clips: list[Clip], rows: list[dict], config: EvalConfig) -> list[tuple[int, int]]:
    """Content x style pairs of the matrix to plot: different actions and different target styles,
    each target other than the content's own style, drawn with the evaluation's seed."""
    rng = np.random.default_rng(config.seed + 1)
    index = {c.name: k for k, c in enumerate(clips)}
    seen, pairs = set(), []
    top = max(config.strengths)
    candidates = [r for r in rows if r["strength"] == top and r["target"] != r["content_style"]]
    for k in rng.permutation(len(candidates)):
        r = candidates[k]
        if r["content_label"] in seen or r["target"] in seen:
            continue
        seen |= {r["content_label"], r["target"]}
        pairs.append((index[r["content"]], index[r["style_clip"]]))
        if len(pairs) == config.curve_pairs:
            break
    return pairs


class _Clock:
    def __init__(self):
        self.t0 = self.last = time.perf_counter()
        self.laps: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.laps[name] = round(now - self.last, 1)
        self.last = now

    @property
    def total(self) -> float:
        return round(time.perf_counter() - self.t0, 1)


def _logger(progress: bool) -> Callable[[str], None]:
    def log(msg: str) -> None:
        if progress:
            print(msg, file=sys.stderr, flush=True)
    return log
