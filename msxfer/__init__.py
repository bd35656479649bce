"""msxfer: motion style transfer on BVH files with a motion-oriented projection flow (M-PFN)."""
__version__ = "0.1.0"
