"""msxfer: motion style transfer on BVH files with a motion-oriented projection flow (M-PFN).

The Python API::

    import msxfer
    ck = msxfer.load_checkpoint()                      # the shipped default checkpoint
    style = msxfer.style_from_bank("old", ck)          # or msxfer.style_from_motions([(m, "s.bvh")], ck)
    out = msxfer.transfer(msxfer.read_bvh("walk.bvh"), style, ck, strength=1.0)
    msxfer.write_bvh("old_walk.bvh", out)

The names are imported on first use (PEP 562), so ``import msxfer`` does not import torch: the
command line starts its worker processes before this process pays for torch, and ``msxfer
--help`` answers at once. ``msxfer.transfer`` is the function; the pipeline behind it is the
module ``msxfer.pipeline``.
"""
from __future__ import annotations

import importlib

__version__ = "0.1.0"

_WHERE = {
    "BvhError": "bvh", "parse_bvh": "bvh", "read_bvh": "bvh", "write_bvh": "bvh",
    "Checkpoint": "checkpoint", "CheckpointError": "checkpoint", "load_checkpoint": "checkpoint",
    "lock_feet": "footlock",
    "Motion": "motion", "Skeleton": "motion", "world_positions": "motion",
    "ImplausibleError": "pipeline", "StyleStats": "pipeline", "TransferError": "pipeline", "style_from_bank": "pipeline",
    "style_from_motions": "pipeline", "transfer": "pipeline",
}

__all__ = sorted(_WHERE) + ["__version__"]


def __getattr__(name: str):
    module = _WHERE.get(name)
    if module is None:  # a submodule, as ``import msxfer; msxfer.rig`` found it when all were imported
        try:
            return importlib.import_module(f".{name}", __name__)
        except ModuleNotFoundError as e:
            if e.name != f"{__name__}.{name}":
                raise
            raise AttributeError(f"module 'msxfer' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # looked up once
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))
