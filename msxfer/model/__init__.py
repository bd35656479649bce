"""The M-PFN: an invertible flow over motion features, and AdaIN between its passes.

Pure torch, no I/O. Build with ``MPFN(FlowConfig(channels=C, cond_channels=Cr))``.
"""

from msxfer.model.adain import adain, style_feature, style_stats
from msxfer.model.config import FlowConfig
from msxfer.model.flow import MPFN, FlowStep

__all__ = ["FlowConfig", "MPFN", "FlowStep", "adain", "style_feature", "style_stats"]
