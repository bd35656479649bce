"""Evaluation of a checkpoint on a labelled test (or validation) split: metrics, a panel of judges'
verdicts, the no-flow baseline, a report.

``evaluate(data_dir, out_dir, checkpoint, EvalConfig(...))`` runs everything and writes
``report.json``, ``report.md``, ``transfers.tsv`` and the figures; the parts are usable alone:

- ``metrics``: pure metric functions (separation, bone length, foot sliding, content consistency, ...)
- ``transfers``: the transfer matrix, identity test and MoST's content consistency
- ``dataset``: the labelled split (training files for the judges, test or validation clips)
- ``panel``, ``representations``, ``estimators``: the judges, what they see, their classifier families
- ``verdicts``: the panel's figures per judge, strength and style, and the worst judge
- ``baseline``: AdaIN on the input features, no flow (the checkpoint with the identity for a flow)
- ``plots``, ``report`` and ``panel_md``: figures, ``report.md`` / ``report.json`` / the terminal table

See ``docs/evaluation.md`` for what each number means.
"""
from .dataset import Clip, Split, load_split
from .run import FORMAT, VERSION, EvalConfig, evaluate

__all__ = ["Clip", "EvalConfig", "FORMAT", "Split", "VERSION", "evaluate", "load_split"]
