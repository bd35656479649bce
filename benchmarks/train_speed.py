"""Training speed at the shipped sizes: clips per second of one training step, on this machine.

    python benchmarks/train_speed.py [--steps 20] [--threads N] [--preset paper|msxfer]

Preprocesses the Xia folder in memory, builds the default model, and times training steps after a
warm-up (ActNorm initialisation and the first step are not timed). A step processes a batch of 32
content clips, 32 positive and 32 style clips of the triplet, and the decoded outputs.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

import torch

from common import XIA, parser
from msxfer.data import preprocess
from msxfer.model.losses import LossWeights
from msxfer.training import TrainConfig, Trainer


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--steps", type=int, default=20, help="timed training steps")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--preset", default="paper", choices=["paper", "msxfer"])
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    from msxfer.cli import PRESETS

    p = PRESETS[args.preset]
    weights = LossWeights(p["w_content"], p["w_style"], p["w_triplet"], p["w_recon"], p["w_quat"],
                          critic_style=p["w_critic_style"], critic_content=p["w_critic_content"], keep=p["w_keep"])
    ds = preprocess([XIA], progress=False)
    with tempfile.TemporaryDirectory() as tmp:
        cfg = TrainConfig(steps=args.steps, weights=weights, critic_steps=50, style_channels=p["style_channels"])
        tr = Trainer(ds, Path(tmp), cfg, dict(steps=8, width=64, heads=2, layers=1, ff=128), progress=False)
        tr.initialise()
        if cfg.uses_critic:
            tr.prepare_critic()
        tr._one_step(tr.model)
        t0 = time.perf_counter()
        for _ in range(args.steps):
            tr._one_step(tr.model)
        dt = (time.perf_counter() - t0) / args.steps
    n_params = sum(p.numel() for p in tr.model.parameters())
    print(f"preset {args.preset}, {n_params} parameters, batch {cfg.batch}, threads {torch.get_num_threads()}")
    print(f"{dt:.3f} s/step   {cfg.batch / dt:.1f} content clips/s   {3 * cfg.batch / dt:.1f} encoded clips/s")


if __name__ == "__main__":
    main()
