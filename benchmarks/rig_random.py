"""Does a transfer commute with re-expressing the clip on a random rig?

For each seed, every file is re-expressed on the rig ``msxfer.rig.random_rig`` draws for that
seed (rest pose, joint axes and rolls, names, root joint, up axis, facing, units, channel orders, and
unless ``--no-insert-remove`` joints inserted and removed; every joint's world position kept), written
as BVH text and read back. Per seed it prints what was drawn and, over the files:

- held: the checkpoint joints held (``msxfer.pipeline.prepare(...).held``; for a file refused for holding
  most of its body, the count its error gives), mean per file on the rig and natively, and in how many
  files the two sets differ (a refused file's counts as different);
- refused: files refused on the rig / natively (a refusal on one side only is a failure to commute);
- content: the styled output of the re-expressed file read back by world positions against the native
  output, in body heights (the native rest height): the max over files and frames, and the mean;
- style clip: the native file styled by the style clip re-expressed on the rig against the native style
  clip's output, the same figures.

The transfer commutes within 1e-3 body heights when the joint set is the same and within 0.02 where
joints were inserted or removed (``tests/test_rig_commute.py``). The summary counts the seeds within
each, over both comparisons and every file (a one-sided refusal counts as outside).

    python benchmarks/rig_random.py [--seeds 10] [--first-seed 0] [--style old] [--style-clip FILE]
        [--files A.bvh B.bvh ...] [--frames N] [--no-insert-remove] [--one-change] [--checkpoint CKPT]

``--one-change``: one row per rig that changes a single thing of the native clip (a rest pose, rolls, a
naming scheme, ...; ``random_rig``'s ``fix``), to tell which change breaks the commutation.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from common import XIA, manifest_files, parser, print_table, single_thread

SAME, CHANGED = 1e-3, 0.02


def attempt(fn):
    """``fn()``, or None when it is refused (a ``TransferError`` or ``RigError``)."""
    from msxfer.pipeline import TransferError
    from msxfer.rig import RigError

    try:
        return fn()
    except (TransferError, RigError):
        return None


def disagreement(native_out, out, info=None) -> tuple[float, float]:
    """Max and mean over frames and common joints, in body heights of the native output's rest pose, of
    the distance between ``out`` (read back through ``info`` when given) and the native output."""
    from msxfer import world_positions
    from msxfer.motion import skeleton_height

    ref = world_positions(native_out)
    got = world_positions(out) if info is None else info.read_back(world_positions(out))
    kept = slice(None) if info is None else info.index >= 0
    d = np.linalg.norm(got[:, kept] - ref[:, kept], axis=-1) / skeleton_height(native_out.skeleton)
    return float(d.max()), float(d.mean())


def held(motion, ck, name) -> tuple[int | None, frozenset | None]:
    """How many checkpoint joints ``prepare`` holds, and which (None where it refuses the clip; the count
    is then read from a refusal for holding most of the body)."""
    from msxfer.pipeline import TransferError, prepare
    from msxfer.rig import RigError

    try:
        p = prepare(motion, ck, name)
    except (TransferError, RigError) as e:
        found = re.search(r"(\d+) of \d+ body joints move where", str(e))
        return (int(found.group(1)) if found else None), None
    return len(p.held), frozenset(ck.skeleton.names[j] for j in p.held)


def as_file(motion, seed: int, insert_remove: bool, fix: dict | None = None):
    """``motion`` on the seed's rig, as BVH text read back, and the rig's ``RigInfo``."""
    from msxfer.bvh import parse_bvh
    from msxfer.bvh.writer import format_bvh
    from msxfer.rig.random_rig import random_rig

    m, info = random_rig(motion, seed, insert_remove=insert_remove, fix=fix)
    return parse_bvh(format_bvh(m), f"seed {seed}"), info


def one_change_at_a_time() -> dict[str, dict]:
    """Rigs that change one thing of the native clip (``random_rig``'s ``fix``), by label."""
    from msxfer.rig.random_rig import NATIVE, REMOVALS, SCALES, SCHEMES, TWISTS

    one = {"rest A": dict(rest="A"), "rest natural": dict(rest="natural"), "rolls": dict(rolls="bones"),
           "rolls, random axes": dict(rolls="all"), **{f"names {n}": dict(names=n) for n in SCHEMES[1:]},
           "thigh-named hip (rename)": dict(hip="rename"), "thigh-named hip (insert)": dict(hip="insert"),
           "root at the origin": dict(root="origin"), "root on the floor": dict(root="floor"),
           "root carrying Z up": dict(root="origin", root_turn=True, up="Z"), "Z up": dict(up="Z"),
           "facing turned": dict(turned=True), **{f"scale {s:g}": dict(scale=s) for s in SCALES[1:]},
           "orders per joint": dict(orders="per joint"), "6 channels": dict(six=True),
           **{f"{t} twist": dict(twists=[t], leaf=False) for t in TWISTS},
           "upper_arm twist (leaf)": dict(twists=["upper_arm"], leaf=True), "spine joint": dict(spine_joint=True),
           **{f"remove {r}": dict(remove=[r]) for r in REMOVALS}}
    return {label: NATIVE | change for label, change in one.items()}


def run(files: list[Path], seeds: range, style_name: str, style_file: Path, frames: int | None,
        insert_remove: bool, checkpoint: str | None, one_change: bool = False) -> None:
    import msxfer

    ck = msxfer.load_checkpoint(checkpoint)
    crop = (lambda m: m) if frames is None else (
        lambda m: m.copy(rotations=m.rotations[:frames].copy(), translations=m.translations[:frames].copy()))
    clips = [crop(msxfer.read_bvh(f)) for f in files]
    bank = msxfer.style_from_bank(style_name, ck)
    style_clip = crop(msxfer.read_bvh(style_file))
    clip_style = msxfer.style_from_motions([(style_clip, style_file.name)], ck)
    native = [attempt(lambda: msxfer.transfer(c, bank, ck)) for c in clips]
    native_clip = [attempt(lambda: msxfer.transfer(c, clip_style, ck)) for c in clips]
    native_held = [held(c, ck, f.name) for c, f in zip(clips, files)]
    print(f"{len(files)} files{'' if frames is None else f' (first {frames} frames)'}, style {style_name!r} "
          f"and style clip {style_file.name}; natively refused: {sum(o is None for o in native)} "
          f"({style_name}), {sum(o is None for o in native_clip)} (style clip)\n")

    cases = [(str(seed), seed, None) for seed in seeds] if not one_change else [
        (label, seeds[0], fix) for label, fix in one_change_at_a_time().items()]
    rows = [("rig" if one_change else "seed", "held rig", "native", "differ", "refused", "content max", "mean", "style clip max", "mean",
             "within")]
    drawn, held_means, held_maxes, within = [], [], [], {SAME: 0, CHANGED: 0}
    for label, seed, fix in cases:
        errors, means, refused, n_held, differ = {"c": [], "s": []}, {"c": [], "s": []}, 0, [], 0
        style_rig, info_s = as_file(style_clip, seed, insert_remove, fix)
        rig_style = attempt(lambda: msxfer.style_from_motions([(style_rig, style_file.name)], ck))
        for clip, f, out_n, out_sn, held_n in zip(clips, files, native, native_clip, native_held):
            m, info = as_file(clip, seed, insert_remove, fix)
            n, h = held(m, ck, f.name)
            if n is not None:
                n_held.append(n)
            differ += h != held_n[1]
            out = attempt(lambda: msxfer.transfer(m, bank, ck))
            out_s = None if rig_style is None else attempt(lambda: msxfer.transfer(clip, rig_style, ck))
            refused += out is None
            for k, got, ref, back in (("c", out, out_n, info), ("s", out_s, out_sn, None)):
                if (got is None) != (ref is None):
                    errors[k].append(np.inf)
                elif got is not None:
                    top, mean = disagreement(ref, got, back)
                    errors[k].append(top)
                    means[k].append(mean)
        top = max(errors["c"] + errors["s"], default=0.0)
        tol = SAME if info.same_joints else CHANGED
        for t in within:
            within[t] += top <= t
        held_means.append(np.mean(n_held) if n_held else np.nan)
        held_maxes.append(max(n_held, default=0))
        drawn.append(str(info))
        rows.append((label, _mean(n_held, ".1f"),
                     _mean([n for n, _ in native_held if n is not None], ".1f"), differ,
                     f"{refused}/{len(files)}" + (" +style clip" if rig_style is None else ""),
                     _fmt(errors["c"]), _mean(means["c"]), _fmt(errors["s"]), _mean(means["s"]),
                     f"{'yes' if top <= tol else 'no'} ({tol:g})"))
    if not one_change:
        for (label, _, _), d in zip(cases, drawn):
            print(f"seed {label}: {d.split(', ', 1)[1]}")
        print()
    print_table(rows)
    print(f"\nheld joints on the rig: mean {np.nanmean(held_means):.1f}, max {max(held_maxes)}; {'rigs' if one_change else 'seeds'} "
          f"within 1e-3 body heights: {within[SAME]}/{len(cases)}, within 0.02: {within[CHANGED]}/{len(cases)} "
          "(content and style clip, every file; a one-sided refusal is outside)")


def _fmt(errors: list[float]) -> str:
    """The largest error, "refusal" when a file was refused on one side only."""
    if not errors:
        return "-"
    return "refusal" if np.isinf(max(errors)) else f"{max(errors):.1e}"


def _mean(values: list[float], fmt: str = ".1e") -> str:
    return format(np.mean(values), fmt) if values else "-"


def main() -> None:
    ap = parser(__doc__, checkpoint=True)
    ap.add_argument("--seeds", type=int, default=10, help="how many seeds (default: %(default)s)")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--files", type=Path, nargs="+", help="content files (default: the Xia test split)")
    ap.add_argument("--style", default="old", help="the bank style (default: %(default)s)")
    ap.add_argument("--style-clip", type=Path, default=XIA / "old_01_000.bvh", help="default: %(default)s")
    ap.add_argument("--frames", type=int, help="only the first N frames of every clip")
    ap.add_argument("--no-insert-remove", action="store_true", help="keep every rig's joint set the original's")
    ap.add_argument("--one-change", action="store_true",
                    help="instead of the seeds' rigs, rigs that change one thing each (with the first seed)")
    a = ap.parse_args()
    single_thread()
    files = a.files or manifest_files(XIA, "test")
    run(files, range(a.first_seed, a.first_seed + a.seeds), a.style, a.style_clip, a.frames,
        not a.no_insert_remove, a.checkpoint, a.one_change)


if __name__ == "__main__":
    main()
