"""Style the example walk three ways with the Python API (load the checkpoint once, reuse it).

    python examples/api_example.py [OUT_DIR]
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import msxfer

HERE = Path(__file__).resolve().parent


def main(out_dir: Path) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    ck = msxfer.load_checkpoint()
    walk = msxfer.read_bvh(HERE / "walk.bvh")
    print(f"checkpoint styles: {', '.join(ck.style_names)}")
    for name, strength in (("old", 1.0), ("proud", 1.0), ("depressed", 0.5)):
        out = msxfer.transfer(walk, msxfer.style_from_bank(name, ck), ck, strength=strength)
        path = out_dir / f"{name}_walk.bvh"
        msxfer.write_bvh(path, out)
        moved = np.abs(msxfer.world_positions(out) - msxfer.world_positions(walk)).max(axis=(1, 2))
        print(f"{path}: {out.n_frames} frames (content {walk.n_frames}), "
              f"mean joint displacement {moved.mean():.2f} file units")
    # A style taken from a clip (here: the run example) instead of the bank:
    run = msxfer.read_bvh(HERE / "run.bvh")
    out = msxfer.transfer(walk, msxfer.style_from_motions([(run, "run.bvh")], ck), ck)
    msxfer.write_bvh(out_dir / "run_styled_walk.bvh", out)


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("styled_examples"))
