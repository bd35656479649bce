"""Every humanoid file in ../shared/data/wild styled twice (--style old, and a Xia clip as the
style): roles found, invariants, plausibility figures (msxfer.rig.plausible), refusals.

    python benchmarks/rig_wild.py [--checkpoint CKPT] [--json]

Per file also the joints held (``pipeline.held_joints``: kept as the content's own motion).
"""
from __future__ import annotations

import json
import time
import warnings
from pathlib import Path

import numpy as np

from common import WILD, XIA, parser, single_thread
from msxfer.bvh import BvhError, read_bvh
from msxfer.checkpoint import load_checkpoint
from msxfer.rig import RigError, checkpoint_rig, find_axes, find_roles
from msxfer.rig.plausible import plausibility
from msxfer.pipeline import TransferError, held_joints, prepare, style_from_bank, style_from_motions, transfer

STYLE_CLIP = XIA / "proud_01_000.bvh"  # a walk of the test split


def run_file(path: Path, ck, styles) -> dict:
    row: dict = {"file": path.name}
    try:
        content = read_bvh(path)
        rig = checkpoint_rig(content, ck, None, path.name)
    except (BvhError, RigError) as e:
        return row | {"status": "refused", "error": " ".join(str(e).split())}
    roles = rig.roles if rig else find_roles(content.skeleton, None, path.name)
    axes = rig.world_axes if rig else find_axes(roles, None, path.name)
    row |= {"native": rig is None, "roles": len(roles.joints), "unmapped": len(roles.unmapped()),
            "up": axes.up_name(), "units": axes.units(), "frames": content.n_frames}
    try:
        row["held"] = held_joints(prepare(content, ck, path.name), ck)
    except (TransferError, RigError):
        row["held"] = None
    for label, style in styles.items():
        t0 = time.time()
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                out = transfer(content, style, ck, 1.0, path.name)
        except TransferError as e:
            row[label] = {"status": "refused", "error": " ".join(str(e).split())}
            continue
        same = bool(np.array_equal(out.translations, content.translations) and out.n_frames == content.n_frames)
        row[label] = plausibility(content, out, roles, axes) | {
            "status": "done", "translations_kept": same, "seconds": round(time.time() - t0, 2),
            "warnings": [str(w.message)[:120] for w in caught]}
    return row


def main(as_json: bool = False, checkpoint: str | None = None) -> None:
    ck = load_checkpoint(checkpoint)
    styles = {"old": style_from_bank("old", ck), "xia_clip": style_from_motions([(read_bvh(STYLE_CLIP), STYLE_CLIP.name)], ck)}
    rows = [run_file(p, ck, styles) for p in sorted(WILD.glob("*.bvh"))]
    if as_json:
        print(json.dumps(rows, indent=1))
        return
    for r in rows:
        if r.get("status") == "refused":
            print(f"{r['file']:40s} refused: {r['error'][:150]}")
            continue
        cells = []
        for label in ("old", "xia_clip"):
            x = r[label]
            cells.append(f"{label}: refused ({x['error'][:90]})" if x["status"] != "done" else
                         f"{label}: tilt {x['tilt_median']:.1f}/{x['tilt_max']:.1f} lean {x['lean_max']:.1f} "
                         f"leg {x['leg_max']:.1f} move {x['move_median']:.3f}/{x['move_max']:.3f} sink {x['sink']:.3f} "
                         f"change {x['change']:.3f}")
        held = "-" if r["held"] is None else len(r["held"])
        print(f"{r['file']:40s} {'native' if r['native'] else 'mapped'} roles {r['roles']} up {r['up']} "
              f"{r['units']} held {held} | " + " | ".join(cells))
    done = [r for r in rows if r.get("held") is not None]
    if done:
        n = [len(r["held"]) for r in done]
        print(f"held joints per file styled: mean {np.mean(n):.1f}, median {np.median(n):g}, most {max(n)}")


if __name__ == "__main__":
    ap = parser(__doc__, checkpoint=True)
    ap.add_argument("--json", action="store_true", help="every figure, as JSON")
    args = ap.parse_args()
    single_thread()
    main(args.json, args.checkpoint)
