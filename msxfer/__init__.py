"""msxfer: motion style transfer on BVH files with a motion-oriented projection flow (M-PFN).

The Python API (loaded lazily, so ``import msxfer`` stays cheap)::

    import msxfer
    ck = msxfer.load_checkpoint()                      # the shipped default checkpoint
    style = msxfer.style_from_bank("old", ck)          # or msxfer.style_from_motions([(m, "s.bvh")], ck)
    out = msxfer.transfer(msxfer.read_bvh("walk.bvh"), style, ck, strength=1.0)
    msxfer.write_bvh("old_walk.bvh", out)
"""
__version__ = "0.1.0"

_API = {
    "read_bvh": "bvh", "write_bvh": "bvh", "parse_bvh": "bvh", "BvhError": "bvh",
    "Motion": "motion", "Skeleton": "motion", "world_positions": "motion",
    "load_checkpoint": "checkpoint", "Checkpoint": "checkpoint", "CheckpointError": "checkpoint",
    "transfer": "transfer", "style_from_bank": "transfer", "style_from_motions": "transfer",
    "StyleStats": "transfer", "TransferError": "transfer",
}

__all__ = sorted(_API) + ["__version__"]


def __getattr__(name: str):
    if name in _API:
        import importlib

        return getattr(importlib.import_module(f".{_API[name]}", __name__), name)
    raise AttributeError(f"module 'msxfer' has no attribute {name!r}")
