"""msxfer: motion style transfer on BVH files with a motion-oriented projection flow (M-PFN).

The Python API::

    import msxfer
    ck = msxfer.load_checkpoint()                      # the shipped default checkpoint
    style = msxfer.style_from_bank("old", ck)          # or msxfer.style_from_motions([(m, "s.bvh")], ck)
    out = msxfer.transfer(msxfer.read_bvh("walk.bvh"), style, ck, strength=1.0)
    msxfer.write_bvh("old_walk.bvh", out)
"""
__version__ = "0.1.0"

from .bvh import BvhError, parse_bvh, read_bvh, write_bvh  # noqa: E402
from .checkpoint import Checkpoint, CheckpointError, load_checkpoint  # noqa: E402
from .footlock import lock_feet  # noqa: E402
from .motion import Motion, Skeleton, world_positions  # noqa: E402
# The function shadows the submodule of the same name on purpose: ``msxfer.transfer(...)``.
from .transfer import StyleStats, TransferError, style_from_bank, style_from_motions, transfer  # noqa: E402

__all__ = ["BvhError", "Checkpoint", "CheckpointError", "Motion", "Skeleton", "StyleStats", "TransferError",
           "load_checkpoint", "lock_feet", "parse_bvh", "read_bvh", "style_from_bank", "style_from_motions", "transfer",
           "world_positions", "write_bvh", "__version__"]
