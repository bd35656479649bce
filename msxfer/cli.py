"""The command line: a thin layer over the library. Each command parses, calls one function, reports.

Results go to stdout, progress and logs to stderr. User errors become one line and a non-zero exit
(``--debug`` shows the traceback instead).
"""
from __future__ import annotations

import functools
import json
import os
import sys
from pathlib import Path

import click

from . import __version__

def _user_errors() -> tuple[type[BaseException], ...]:
    from .bvh import BvhError
    from .checkpoint import CheckpointError
    from .data import DataError
    from .preview import PreviewError
    from .reports import ReportError
    from .rig import RigError
    from .training import TrainError
    from .pipeline import TransferError

    return (BvhError, CheckpointError, DataError, PreviewError, ReportError, RigError, TrainError, TransferError,
            OSError)


def friendly(fn):
    """Turn the library's user errors into one ``click.ClickException`` line."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        debug = click.get_current_context().find_root().params.get("debug", False)
        try:
            return fn(*args, **kwargs)
        except click.ClickException:
            raise
        except KeyboardInterrupt:
            raise click.ClickException("interrupted") from None
        except _user_errors() as e:
            if debug:
                raise
            raise click.ClickException(_one_line(e)) from None
    return wrapper


def _one_line(e: BaseException) -> str:
    if isinstance(e, OSError) and e.filename:
        return f"{e.filename}: {e.strerror or e}"
    return " ".join(str(e).split()) or type(e).__name__


def _examples(*lines: str) -> str:
    """A command's help epilog: example command lines, kept as written (click's ``\\b``)."""
    return "\b\nExamples:\n" + "\n".join(f"  {line}" for line in lines)


def _emit(result: dict, as_json: bool, human: str) -> None:
    click.echo(json.dumps(result, indent=2, default=str) if as_json else human)


def entry() -> None:
    """The console script and ``python -m msxfer``: ``main``, then, once torch is loaded, an
    immediate exit after flushing stdout and stderr.

    The interpreter's teardown after ``import torch`` (collecting its modules' objects) takes
    0.35-0.5 s on a 2-core machine, a twentieth of styling the whole Xia folder, and it has nothing
    left to do: each command has written and closed its files, and closed its workers, before it
    returns. A traceback (``--debug``) takes the normal way out."""
    try:
        main()
        code = 0
    except SystemExit as e:
        code = e.code
    if "torch" not in sys.modules:
        sys.exit(code)
    if not isinstance(code, int):
        if code is not None:
            click.echo(code, err=True)
        code = 0 if code is None else 1
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more can reach it
            pass
    os._exit(code)


CHECKPOINT_HELP = ("A checkpoint file or shipped name. Default: xia-any-rig, which reads every rig alike from "
                   "joint positions; xia reads files by their rest pose (the Xia skeleton's own).")

@click.group(context_settings={"help_option_names": ["-h", "--help"]}, epilog=_examples(
    "msxfer transfer walk.bvh --style old -o old_walk.bvh    # start here",
    "msxfer styles                                           # the named styles",
    "msxfer skeleton take.bvh                                # can this rig be styled?",
    "msxfer COMMAND --help                                   # options and examples"))
@click.version_option(__version__, prog_name="msxfer")
@click.option("--debug", is_flag=True, help="Show tracebacks instead of one-line errors.")
def main(debug: bool) -> None:
    """Transfer the style of one motion-capture clip onto the content of another (BVH files).

    Start with `transfer`: a BVH file (or a folder of them) and a named style or a style clip.
    On a skeleton other than the checkpoint's, `skeleton` first says how msxfer reads it."""
    import warnings

    # library warnings (an unusual input) as one plain line on stderr
    warnings.showwarning = lambda message, category, *args, **kw: click.echo(f"Warning: {message}", err=True)


@main.command()
@click.argument("data_dirs", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Dataset file to write (.npz).")
@click.option("--fps", default=30.0, show_default=True, help="Model frame rate.")
@click.option("--window", default=32, show_default=True, help="Clip length in model frames.")
@click.option("--stride", default=8, show_default=True, help="Frames between clip starts.")
@click.option("--holdout-style", multiple=True, help="Leave this style out of training (repeatable).")
@click.option("--holdout-content", multiple=True,
              help="Leave this action (content label) out of training (repeatable).")
@click.option("--pattern", default=None, help="File-name regex with (?P<style>...) [and (?P<content>...)]; "
              "default: the folder's MANIFEST.tsv, else '{style}_{content}_...'.")
@click.option("--split-column", default=None, help="Manifest column with train/test (default: split or aberman_split).")
@click.option("--test-fraction", default=0.1, show_default=True, help="Test share when no split column exists.")
@click.option("--reading", type=click.Choice(["rest", "motion", "frames"]), default="frames", show_default=True,
              help="How files are read onto the skeleton: from joint positions on every frame (the "
                   "default checkpoint's reading: the trained checkpoint reads every rig alike), by motion "
                   "frames averaged over each clip, or by their rest pose (the Xia skeleton's own rotations; "
                   "see docs/training.md).")
@click.option("--force", is_flag=True, help="Overwrite an existing output file.")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable summary on stdout.")
@friendly
def preprocess(data_dirs, output, fps, window, stride, holdout_style, holdout_content, pattern, split_column,
               test_fraction, reading, force, as_json):
    """Turn labelled BVH folders into a clip dataset for training."""
    from .data import TEST, TRAIN, VALIDATION, preprocess as run

    if output.exists() and not force:
        raise click.ClickException(f"{output}: already exists (use --force to overwrite)")
    ds = run(list(data_dirs), fps, window, stride, tuple(holdout_style), pattern, split_column, test_fraction,
             holdout_contents=tuple(holdout_content), reading=reading)
    ds.save(output)
    summary = dict(output=str(output), files=len(ds.files), clips=len(ds.x),
                   train_clips=int((ds.split == TRAIN).sum()), test_clips=int((ds.split == TEST).sum()),
                   validation_clips=int((ds.split == VALIDATION).sum()),
                   validation_files=len(ds.meta["validation_files"]),
                   channels=int(ds.x.shape[1]), styles=ds.style_names, skipped_short=len(ds.meta["skipped_short"]))
    _emit(summary, as_json, f"{output}: {summary['clips']} clips ({summary['train_clips']} train, "
          f"{summary['validation_clips']} validation from {summary['validation_files']} files, "
          f"{summary['test_clips']} test) from {summary['files']} files, styles: {', '.join(ds.style_names)}")


PRESETS = {
    # The paper's configuration (eq. 4-9 with its weights), kept reproducible.
    "paper": dict(w_content=3.0, w_style=3.0, w_triplet=0.1, w_recon=4.0, w_quat=1.0, w_critic_style=0.0,
                  w_critic_content=0.0, w_keep=0.0, w_motion=0.0, w_rhythm=0.0, style_channels=0, style_target="clip", separation="paper", silhouette_target=1.0),
    # The paper's losses plus losses on the decoded output (a frozen critic), with AdaIN moving only
    # the style offsets of the statistics (msxfer.style_offsets); see docs/results-quality.md.
    "msxfer": dict(w_content=3.0, w_style=3.0, w_triplet=0.1, w_recon=0.0, w_quat=1.0, w_critic_style=1.0,
                   w_critic_content=1.0, w_keep=1.0, w_motion=0.0, w_rhythm=0.0, style_channels=0, style_target="offset", separation="paper", silhouette_target=1.0),
}


@main.command(epilog=_examples(
    "msxfer preprocess ../shared/data/xia -o xia.npz",
    "msxfer train xia.npz -o runs/xia --preset msxfer --w-motion 30 --steps 750",
    "msxfer train xia.npz -o runs/xia --steps 1500 --resume          # continue exactly",
    "torchrun --nproc_per_node 2 -m msxfer train xia.npz -o runs/ddp  # data parallel",
    "msxfer transfer walk.bvh --style old --checkpoint runs/xia/model.pt -o out.bvh"))
@click.argument("dataset", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("-o", "--output", "run_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Run directory (config, log, checkpoints).")
@click.option("--preset", default="paper", type=click.Choice(sorted(PRESETS)), show_default=True,
              help="Loss configuration; the options below override single values.")
@click.option("--steps", default=3000, show_default=True)
@click.option("--batch", default=32, show_default=True)
@click.option("--lr", default=5e-4, show_default=True)
@click.option("--seed", default=0, show_default=True)
@click.option("--device", default="auto", type=click.Choice(["auto", "cpu", "cuda"]), show_default=True)
@click.option("--flow-steps", default=8, show_default=True, help="Flow steps K (paper: 16).")
@click.option("--width", default=64, show_default=True, help="Transformer width.")
@click.option("--heads", default=2, show_default=True)
@click.option("--layers", default=1, show_default=True, help="Encoder layers per coupling.")
@click.option("--coupling", default="transformer", type=click.Choice(["transformer", "conv"]), show_default=True)
@click.option("--temporal", default="interpolate", type=click.Choice(["interpolate", "squeeze", "none"]),
              show_default=True)
@click.option("--w-content", type=float, help="Eq. 4 weight (paper 3).")
@click.option("--w-style", type=float, help="Eq. 5 weight (paper 3).")
@click.option("--w-triplet", type=float, help="Eq. 6 weight (paper 0.1).")
@click.option("--w-recon", type=float, help="Eq. 7 weight (paper 4).")
@click.option("--w-quat", type=float, help="Eq. 8 weight (paper 1).")
@click.option("--w-critic-style", type=float, help="Decoded output read as the target style by the critic.")
@click.option("--w-critic-content", type=float, help="Decoded output read as the content's motion by the critic.")
@click.option("--w-keep", type=float, help="L1 between decoded output and content features.")
@click.option("--w-motion", type=float, help="The decoded output's pose and velocity statistics against the "
              "content's moved by style offsets fitted on the input features.")
@click.option("--w-rhythm", type=float, help="The decoded output's log energy in frequency bands of the window "
              "(rhythm, bounce) against the content's moved by style offsets fitted on the input features.")
@click.option("--style-channels", type=int, help="Latent channels that carry style (AdaIN there only); 0 = all.")
@click.option("--style-target", type=click.Choice(["clip", "offset"]),
              help="AdaIN target: the style clip's statistics (paper), or the content's with only their style part "
                   "moved, per action (msxfer.style_offsets).")
@click.option("--separation", type=click.Choice(["paper", "silhouette", "ratio", "soft-ratio"]),
              help="Style-separation term (weight --w-triplet): eq. 6 as written (absolute margin), the "
                   "silhouette of the batch's latent style statistics by style, or eq. 6 over every triplet of "
                   "the batch with a relative margin (another style 3 times farther), or that with a softplus "
                   "for its hinge.")
@click.option("--silhouette-target", type=float,
              help="With --separation silhouette: each clip's silhouette counts up to this value (default 1).")
@click.option("--strength-mix", default=0.0, show_default=True, type=float,
              help="Share of each batch transferred at a random strength in [0, 1] (the rest at 1), so that "
                   "strengths below 1 are trained too.")
@click.option("--hold-roleless", is_flag=True,
              help="The joints with no role (fingers) read at their training mean, in training and in every "
                   "transfer, so that files on other skeletons (which cannot give them) are read as native ones.")
@click.option("--save-every", default=250, show_default=True)
@click.option("--resume", is_flag=True, help="Continue the run in the run directory exactly.")
@click.option("--json", "as_json", is_flag=True)
@friendly
def train(dataset, run_dir, preset, steps, batch, lr, seed, device, flow_steps, width, heads, layers, coupling,
          temporal, strength_mix, hold_roleless, save_every, resume, as_json, **loss_options):
    """Train M-PFN on a preprocessed dataset (torchrun for several processes)."""
    from .model.losses import LossWeights
    from .training import TrainConfig, run_training

    opts = dict(PRESETS[preset])
    opts.update({k: v for k, v in loss_options.items() if v is not None})
    weights = LossWeights(opts["w_content"], opts["w_style"], opts["w_triplet"], opts["w_recon"], opts["w_quat"],
                          critic_style=opts["w_critic_style"], critic_content=opts["w_critic_content"],
                          keep=opts["w_keep"], motion=opts["w_motion"], rhythm=opts["w_rhythm"], separation=opts["separation"],
                          silhouette_target=opts["silhouette_target"])
    cfg = TrainConfig(steps=steps, batch=batch, lr=lr, seed=seed, device=device, save_every=save_every,
                      weights=weights, style_channels=opts["style_channels"], style_target=opts["style_target"],
                      strength_mix=strength_mix, hold_roleless=hold_roleless)
    overrides = dict(steps=flow_steps, width=width, heads=heads, layers=layers, coupling=coupling,
                     temporal=temporal, ff=2 * width)
    result = run_training(dataset, run_dir, cfg, overrides, resume=resume)
    if result is None:  # not rank 0 under torchrun
        return
    _emit(result, as_json, f"{result['checkpoint']}: {result['steps']} steps in {result['seconds']} s, "
          + ", ".join(f"{k} {v:.4g}" for k, v in result["loss"].items()))


@main.command(epilog=_examples(
    "msxfer transfer walk.bvh --style old -o old_walk.bvh",
    "msxfer transfer walk.bvh proud_clip.bvh -o proud_walk.bvh --strength 0.7",
    "msxfer transfer walk.bvh style_clips/ -o out.bvh              # style pooled over a folder",
    "msxfer transfer takes/ --style proud -o styled/ --jobs 2       # a folder, recursively",
    "msxfer transfer takes/ s.bvh -o styled/ --shard 3/8 --json     # slice 3 of 8, JSON report",
    "msxfer transfer take.bvh --style old --joint-map map.json -o out.bvh"))
@click.argument("content", required=False, type=click.Path(path_type=Path))
@click.argument("style_path", metavar="[STYLE]", required=False, type=click.Path(path_type=Path))
@click.option("--style", "style_name", default=None, help="A named style of the checkpoint (see `msxfer styles`).")
@click.option("-o", "--output", type=click.Path(path_type=Path), help="Output .bvh, or folder for a folder of contents.")
@click.option("--strength", default=1.0, show_default=True, type=float, help="0 = content unchanged, 1 = full style.")
@click.option("--checkpoint", default=None, type=click.Path(path_type=Path), help=CHECKPOINT_HELP)
@click.option("--foot-lock/--no-foot-lock", default=True, show_default=True,
              help="Hold the feet to the content's while its feet are planted (leg IK), so no sliding is added.")
@click.option("--jobs", default=1, show_default=True, type=click.IntRange(1, 256), help="Worker processes.")
@click.option("--shard", default=None, metavar="I/N", help="Only the I-th of N deterministic slices of a folder.")
@click.option("--force", is_flag=True, help="Overwrite existing output files.")
@click.option("--list-styles", is_flag=True, help="List the checkpoint's named styles and exit.")
@click.option("--joint-map", default=None, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="JSON object role -> joint name for the content files (see `msxfer skeleton`).")
@click.option("--style-joint-map", default=None, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="The same for the style clips.")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable report on stdout.")
@friendly
def transfer(content, style_path, style_name, output, strength, checkpoint, foot_lock, jobs, shard, force, list_styles,
             joint_map, style_joint_map, as_json):
    """Transfer a style onto CONTENT (a .bvh file or a folder of them).

    The style is a clip STYLE (.bvh), a folder of clips of one style (statistics pooled), or
    --style NAME from the checkpoint's style bank.
    """
    from . import batch
    from .rig import load_joint_map

    joint_map = load_joint_map(joint_map) if joint_map else None
    style_joint_map = load_joint_map(style_joint_map) if style_joint_map else None
    if list_styles:
        return _print_styles(_load(checkpoint), as_json)
    if content is None or output is None:
        raise click.UsageError("need CONTENT and -o OUTPUT (or --list-styles)")
    if not content.exists():
        raise click.ClickException(f"{content}: no such file or folder")
    if (style_path is None) == (style_name is None):
        raise click.UsageError("give exactly one style: a STYLE file/folder or --style NAME")
    files = ()
    if style_path is not None:
        if not style_path.exists():
            raise click.ClickException(f"{style_path}: no such file or folder")
        files = tuple(str(p) for p in batch.scan_folder(style_path)) if style_path.is_dir() else (str(style_path),)
        if not files:
            raise click.ClickException(f"{style_path}: no .bvh style clips found")
    try:
        jobs_list = batch.plan(content, output, shard)
    except ValueError as e:
        raise click.ClickException(str(e)) from None
    blocked = batch.check_outputs(jobs_list, [j.input for j in jobs_list] + list(files), force)
    blocked_in = {r.input for r in blocked}
    todo = [j for j in jobs_list if j.input not in blocked_in]
    # the workers start first: they import torch and load the checkpoint while this process does
    with batch.Workers(batch.extra_workers(todo, jobs), checkpoint) as workers:
        ck = _load(checkpoint)
        stats = batch.resolve_style(batch.StyleRequest(style_name, files), ck, style_joint_map)
        results = batch.run_jobs(todo, ck, stats, strength, jobs, foot_lock=foot_lock, joint_map=joint_map,
                                 started=workers) + blocked
    order = {j.input: k for k, j in enumerate(jobs_list)}
    results.sort(key=lambda r: order[r.input])
    _report(results, as_json, single=not content.is_dir())
    if any(r.status == "failed" for r in results):
        sys.exit(1)
    if content.is_file() and results and results[0].status == "skipped":
        raise click.ClickException(results[0].error)


def _load(checkpoint):
    from .checkpoint import load_checkpoint

    return load_checkpoint(checkpoint)


TABLE_ROWS = 40  # a folder of more files lists in its table only those that failed, were skipped or warn


def _report(results, as_json: bool, single: bool) -> None:
    for r in results:
        if r.warning:
            click.echo(f"Warning: {r.warning}", err=True)
    if as_json:
        counts = {s: sum(r.status == s for r in results) for s in ("done", "failed", "skipped")}
        click.echo(json.dumps(dict(files=[r.to_dict() for r in results], **counts), indent=2))
        return
    if single:
        r = results[0]
        if r.status == "done":
            click.echo(f"{r.output}: {r.frames} frames written ({r.seconds:.2f} s)")
        elif r.status == "failed":
            click.echo(f"Error: {r.error}", err=True)
        return
    from rich.console import Console
    from rich.table import Table

    # a large folder's table lists the files that need a look; --json lists every file
    plain = [r for r in results if r.status == "done" and not r.warning] if len(results) > TABLE_ROWS else []
    listed = [r for r in results if r.status != "done" or r.warning] if plain else results
    table = Table(title="msxfer transfer")
    for col in ("input", "status", "frames", "seconds", "note"):
        table.add_column(col)
    for r in listed:
        table.add_row(r.input, r.status, str(r.frames) if r.frames else "", f"{r.seconds:.2f}",
                      r.error or ("unusual input, see the warning" if r.warning else ""))
    con = Console(width=160)
    if listed:
        con.print(table)
    counts = {s: sum(r.status == s for r in results) for s in ("done", "failed", "skipped")}
    more = f" ({len(plain)} done without a note are not listed; --json lists every file)" if plain else ""
    con.print(f"{counts['done']} done, {counts['failed']} failed, {counts['skipped']} skipped{more}")
    for r in results:  # the table shortens long paths: each failure in full, one line each
        if r.status == "failed":
            click.echo(f"Error: {r.error if r.input in r.error else f'{r.input}: {r.error}'}", err=True)


@main.group()
def report() -> None:
    """Work with the JSON reports of transfer --json."""


@report.command("merge")
@click.argument("reports", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), help="Write the merged report here.")
@click.option("--force", is_flag=True, help="Overwrite an existing output file.")
@click.option("--json", "as_json", is_flag=True, help="The merged report on stdout.")
@friendly
def report_merge(reports, output, force, as_json):
    """Merge the --json reports of shards (a job array) into one; exit 1 if any file failed."""
    from .fileio import atomic_path
    from .reports import merge, summary_line

    if output is not None and output.exists() and not force:
        raise click.ClickException(f"{output}: already exists (use --force to overwrite)")
    merged = merge(list(reports))
    if output is not None:
        with atomic_path(output) as tmp:
            Path(tmp).write_text(json.dumps(merged, indent=2), encoding="utf-8")
    _emit(merged, as_json, summary_line(merged))
    if merged["failed"]:
        sys.exit(1)


def _print_styles(ck, as_json: bool) -> None:
    held = list(ck.extra.get("holdout_styles", []))
    named = sorted(ck.style_bank)  # the names --style takes: styles with training clips
    info = dict(checkpoint=ck.path, styles=named, fps=ck.fps, joints=len(ck.skeleton.names),
                step=ck.step, holdout_styles=held)
    lines = named + [f"({h}: held out of training; give a clip of it as STYLE)" for h in held]
    _emit(info, as_json, "\n".join(lines))


@main.command()
@click.option("--checkpoint", default=None, type=click.Path(path_type=Path), help=CHECKPOINT_HELP)
@click.option("--json", "as_json", is_flag=True)
@friendly
def styles(checkpoint, as_json):
    """List the named styles of a checkpoint."""
    _print_styles(_load(checkpoint), as_json)


@main.command(epilog=_examples(
    "msxfer exemplars ../shared/data/xia --checkpoint xia -o xia-bank.pt",
    "msxfer transfer walk.bvh --style old --checkpoint xia-bank.pt -o walk_old.bvh"))
@click.argument("data_dir", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--checkpoint", default=None, type=click.Path(path_type=Path), help=CHECKPOINT_HELP)
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Checkpoint to write: the given one with the exemplar bank.")
@click.option("--pattern", default=None, help="File-name regex with (?P<style>...) and (?P<content>...); "
              "default: the folder's MANIFEST.tsv.")
@click.option("--split-column", default=None, help="Manifest column with train/test (default: split or aberman_split).")
@click.option("--test-fraction", default=0.1, show_default=True, help="Test share when no split column exists.")
@click.option("--force", is_flag=True, help="Overwrite an existing output file.")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable summary on stdout.")
@friendly
def exemplars(data_dir, checkpoint, output, pattern, split_column, test_fraction, force, as_json):
    """Add an exemplar bank to a checkpoint: half of each style and action's training clips, which
    transfers align to their content (docs/transfer.md); evaluate's judges train on the other half."""
    from dataclasses import replace

    from .checkpoint import save_checkpoint
    from .exemplar_build import bank_files, build_bank

    if output.exists() and not force:
        raise click.ClickException(f"{output}: already exists (use --force to overwrite)")
    ck = _load(checkpoint)
    chosen, rest = bank_files(data_dir, ck, pattern, split_column, test_fraction)
    if not chosen:
        raise click.ClickException(f"{data_dir}: no labelled training files with an action for the bank")
    bank, skipped = build_bank(ck, chosen, lambda m: click.echo(m, err=True))
    if not bank.exemplars:
        raise click.ClickException(f"{data_dir}: none of the {len(chosen)} bank files could be encoded")
    save_checkpoint(replace(ck, exemplars=bank), output)
    info = dict(output=str(output), exemplars=len(bank.exemplars), styles=bank.styles,
                actions=sorted({e.action for e in bank.exemplars}), bank_files=bank.files,
                judge_files=len(rest), skipped=skipped, megabytes=round(output.stat().st_size / 1e6, 1))
    _emit(info, as_json, f"{output}: {len(bank.exemplars)} exemplars of {len(bank.styles)} styles and "
          f"{len(info['actions'])} actions ({info['megabytes']} MB); evaluate trains its judges on the other "
          f"{len(rest)} training files" + (f"; {len(skipped)} skipped" if skipped else ""))


@main.command("blender-addon", epilog=_examples(
    "msxfer blender-addon -o msxfer_blender.zip   # Blender: Preferences > Get Extensions > Install from Disk"))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Zip to write, for Blender's Install from Disk (docs/blender.md).")
@click.option("--force", is_flag=True, help="Overwrite an existing output file.")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable summary on stdout.")
@friendly
def blender_addon(output, force, as_json):
    """Write the Blender add-on (Blender 4.2+) that styles an armature's action, as a zip."""
    from .blender.package import write_addon_zip

    if output.exists() and not force:
        raise click.ClickException(f"{output}: already exists (use --force to overwrite)")
    info = write_addon_zip(output)
    _emit(info, as_json, f"{output}: Blender add-on msxfer_blender {info['version']} ({len(info['files'])} files)")


@main.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Preview to write: .gif, .mp4 (needs imageio-ffmpeg) or .png (contact sheet).")
@click.option("--labels", default=None, help="Comma-separated panel titles, one per file (default: file names).")
@click.option("--fps", default=15.0, show_default=True, help="Preview frame rate; every file is resampled to it.")
@click.option("--size", default=320, show_default=True, help="Pixels of one square panel.")
@click.option("--overlay", is_flag=True, help="All motions in one panel, one colour each.")
@click.option("--follow/--fixed", default=True, show_default=True,
              help="Camera follows the character, or stays fixed in the world.")
@click.option("--names", is_flag=True, help="Draw joint names.")
@click.option("--sheet-every", "every", type=int, default=None,
              help="Every K-th preview frame (default for .png: about 8 per row).")
@click.option("--max-frames", default=300, show_default=True, help="Frame budget; longer clips are subsampled.")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable summary on stdout.")
@friendly
def preview(files, output, labels, fps, size, overlay, follow, names, every, max_frames, as_json):
    """Stick figures of FILES side by side (or overlaid) as a GIF, an MP4 or a PNG contact sheet."""
    from .preview import render_files

    info = render_files(list(files), output, [s.strip() for s in labels.split(",")] if labels else None,
                        fps=fps, size=size, overlay=overlay, follow=follow, joint_names=names,
                        max_frames=max_frames, every=every)
    _emit(info, as_json, f"{info['output']}: {info['frames']} frames, {info['size'][0]}x{info['size'][1]} px"
          + (f" ({info['note']})" if info["note"] else ""))


@main.command(epilog=_examples(
    "msxfer skeleton take.bvh other.bvh",
    "msxfer skeleton --json takes/*.bvh > roles.json",
    "msxfer skeleton take.bvh --joint-map map.json     # map.json: {\"hips\": \"Pelvis\", ...}"))
@click.argument("files", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--checkpoint", default=None, type=click.Path(path_type=Path), help=CHECKPOINT_HELP)
@click.option("--joint-map", default=None, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="JSON object role -> joint name, overriding the roles found.")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable report on stdout.")
@friendly
def skeleton(files, checkpoint, joint_map, as_json):
    """Joint roles, unmapped joints, up axis, units and frame rate of FILES, and whether the
    checkpoint can style them."""
    from .skeleton_report import describe_files

    infos = describe_files([str(f) for f in files], checkpoint, joint_map)
    from .skeleton_report import human

    _emit(infos if len(infos) > 1 else infos[0], as_json, "\n".join(human(i) for i in infos))
    if not all(i["can_style"] for i in infos):
        sys.exit(1)


@main.command(epilog=_examples(
    "msxfer evaluate ../shared/data/xia -o report/ --split validation   # make choices here",
    "msxfer evaluate ../shared/data/xia -o report/                      # the test split, once",
    "msxfer evaluate ../shared/data/xia -o report/ --checkpoint runs/xia/model.pt --strengths 1"))
@click.argument("data_dir", type=click.Path(path_type=Path))
@click.option("-o", "--output", "report_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Report folder (report.json, report.md, transfers.tsv, pngs).")
@click.option("--checkpoint", default=None, type=click.Path(path_type=Path), help=CHECKPOINT_HELP)
@click.option("--strengths", default="0.5,1,1.5", show_default=True, help="Comma-separated style strengths.")
@click.option("--split", "split", type=click.Choice(["test", "validation"]), default="test", show_default=True,
              help="Which split to score: make every choice on validation, touch test once.")
@click.option("--foot-lock/--no-foot-lock", default=True, show_default=True,
              help="Evaluate transfers with the foot lock on (as `transfer` does by default) or off.")
@click.option("--json", "as_json", is_flag=True, help="The whole report as JSON on stdout.")
@friendly
def evaluate(data_dir, report_dir, checkpoint, strengths, split, foot_lock, as_json):
    """Evaluate a checkpoint on the labelled test (or validation) split of DATA_DIR (a panel of judges,
    the no-flow baseline, metrics, report)."""
    from .evaluation import EvalConfig, evaluate as run
    from .evaluation.report import json_safe, rich_table

    try:
        values = tuple(float(s) for s in strengths.split(",") if s.strip())
    except ValueError:
        raise click.ClickException(f"--strengths {strengths!r}: expected numbers separated by commas") from None
    result = run(data_dir, report_dir, checkpoint, EvalConfig(strengths=values, foot_lock=foot_lock, split=split))
    if as_json:
        _emit(json_safe(result), True, "")
        return
    from rich.console import Console

    Console(width=120).print(rich_table(result))
    click.echo(f"report: {report_dir / 'report.md'}")
