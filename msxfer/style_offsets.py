"""Style offsets: what AdaIN changes so that a clip takes on a style without the style clip's action.

A clip's latent statistics ``f = concat(mean, log std)`` per channel carry its style and its action
at once: a kick's statistics are not a walk's, whatever the style. Plain AdaIN copies all of the
style clip's ``f``, so a walk given the statistics of an old man's kick becomes a kick (measured:
that is most of the content plain AdaIN loses). Here the statistics are modelled on the training
clips as additive in style and content (least squares),

    f  ~  mu + A[style] + B[content],

and ``A`` is each style's offset. A clip's offset is estimated from its statistics alone (no labels
needed at transfer time): a logistic regression gives its style probabilities, which weight the
offsets. (A ridge regression of ``A[style]`` on ``f`` was measured too; it shrinks the offsets and
reached less style, see docs/results.md.) The target of a transfer
keeps the content's statistics and swaps only the style part:

    f_target = f_c - a(f_c) + a_s,

where ``a_s`` is the style clip's estimated offset ``a(f_s)``, or ``A[s]`` for a named style. The
style of the content itself gives ``f_target = f_c``: the identity. Training uses the labelled
offsets (``A[s_target] - A[s_content]``), which a model then learns to act on.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


def stat_vector(mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    """``(..., C')`` mean and std -> ``(..., 2C')`` ``concat(mean, log std)``."""
    return np.concatenate([mean, np.log(std)], axis=-1)


def split_vector(f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of ``stat_vector``: ``(mean, std)``."""
    n = f.shape[-1] // 2
    return f[..., :n], np.exp(f[..., n:])


def fit_offsets(f: np.ndarray, style: np.ndarray, content: np.ndarray, n_styles: int) -> np.ndarray:
    """Least-squares style offsets ``A (n_styles, D)`` of ``f ~ mu + A[style] + B[content]`` over clips
    ``f (N, D)``; ``content`` -1 (unknown) is one more content group. Offsets are centred over the
    styles present (sum zero), so only their differences matter; an absent style gets zeros."""
    f = np.asarray(f, dtype=np.float64)
    present = np.unique(style)
    groups = np.unique(content)
    s_col = {s: k for k, s in enumerate(present)}
    c_col = {c: k for k, c in enumerate(groups)}
    design = np.zeros((len(f), 1 + len(present) + len(groups) - 1))
    design[:, 0] = 1.0
    for i, (s, c) in enumerate(zip(style, content)):
        design[i, 1 + s_col[s]] = 1.0
        if c_col[c]:  # the first content group is the reference level
            design[i, len(present) + c_col[c]] = 1.0
    coef, *_ = np.linalg.lstsq(design, f, rcond=None)  # minimum norm: style columns are free up to a shift
    a = coef[1:1 + len(present)]
    a = a - a.mean(axis=0)
    out = np.zeros((n_styles, f.shape[1]))
    out[present] = a
    return out


@dataclass
class StyleMap:
    """The styles' offsets and a label-free estimator of a clip's offset: a multinomial logistic
    regression of the style on the standardised ``f``, whose probabilities weight the offsets,
    ``a(f) = softmax(coef @ (f - f_mean) / f_std + intercept) @ A``. A clip of a style the model
    never saw gets a mixture of the known styles' offsets (the nearest it can express)."""

    f_mean: np.ndarray  # (D,)
    f_std: np.ndarray  # (D,)
    coef: np.ndarray  # (K, D), one row per style present in training
    intercept: np.ndarray  # (K,)
    classes: list[str]  # (K,) the styles of coef's rows
    offsets: dict[str, np.ndarray]  # style name -> A[s] (D,)

    def probabilities(self, f: np.ndarray) -> np.ndarray:
        """Style probabilities ``(K,)`` of a clip's ``f (D,)``."""
        logits = self.coef @ ((f - self.f_mean) / self.f_std) + self.intercept
        e = np.exp(logits - logits.max())
        return e / e.sum()

    def offset(self, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
        """Estimated style offset of a clip with latent statistics ``mean, std (C',)``."""
        p = self.probabilities(stat_vector(mean, std))
        return p @ np.stack([self.offsets[c] for c in self.classes])

    def target(self, mean: np.ndarray, std: np.ndarray, offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Statistics ``(mean, std)`` of a clip ``(mean, std)`` given the style ``offset``."""
        f = stat_vector(mean, std) - self.offset(mean, std) + offset
        return split_vector(f)

    def to_payload(self) -> dict:
        t = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float64)  # noqa: E731
        return {"f_mean": t(self.f_mean), "f_std": t(self.f_std), "coef": t(self.coef),
                "intercept": t(self.intercept), "classes": list(self.classes),
                "offsets": {k: t(v) for k, v in self.offsets.items()}}

    @classmethod
    def from_payload(cls, p: dict) -> "StyleMap":
        n = lambda v: v.double().numpy() if isinstance(v, torch.Tensor) else np.asarray(v, dtype=np.float64)  # noqa: E731
        return cls(n(p["f_mean"]), n(p["f_std"]), n(p["coef"]), n(p["intercept"]), list(p["classes"]),
                   {k: n(v) for k, v in p["offsets"].items()})


def fit_style_map(mean: np.ndarray, std: np.ndarray, style: np.ndarray, content: np.ndarray,
                  style_names: list[str], c: float = 1.0, seed: int = 0) -> StyleMap:
    """Fit offsets and their estimator on clips with latent statistics ``mean, std (N, C')``
    (``c``: inverse regularisation strength of the logistic regression)."""
    from sklearn.linear_model import LogisticRegression

    f = stat_vector(np.asarray(mean, dtype=np.float64), np.asarray(std, dtype=np.float64))
    A = fit_offsets(f, style, content, len(style_names))
    f_mean, f_std = f.mean(0), f.std(0) + 1e-8
    present = np.unique(style)
    if len(present) < 2:
        raise ValueError("style offsets need clips of at least two styles")
    clf = LogisticRegression(C=c, max_iter=5000, random_state=seed).fit((f - f_mean) / f_std, style)
    coef, intercept = clf.coef_, clf.intercept_
    if len(present) == 2:  # sklearn gives one row for two classes: logits (0, z) softmax alike
        coef, intercept = np.stack([-coef[0] / 2, coef[0] / 2]), np.array([-intercept[0] / 2, intercept[0] / 2])
    classes = [style_names[k] for k in clf.classes_]
    offsets = {style_names[k]: A[k] for k in present}
    return StyleMap(f_mean, f_std, coef, intercept, classes, offsets)


def pool_by_file(mean: np.ndarray, std: np.ndarray, file: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Window statistics ``(N, C')`` pooled per file (the statistics of the windows' union, overlaps
    counted again): ``(mean (F, C'), std (F, C'), first window of each file (F,))``, the kind of
    statistics a transfer computes over a whole clip."""
    files, first, inverse = np.unique(file, return_index=True, return_inverse=True)
    count = np.bincount(inverse, minlength=len(files))[:, None]
    m = np.zeros((len(files), mean.shape[1]))
    sq = np.zeros_like(m)
    np.add.at(m, inverse, mean)
    np.add.at(sq, inverse, std ** 2 + mean ** 2)
    m, sq = m / count, sq / count
    return m, np.sqrt(np.maximum(sq - m ** 2, 1e-12)), first


def shifted_stats(mean: torch.Tensor, std: torch.Tensor, delta: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Torch form of a shift for training: latent stats ``(B, C', 1)`` moved by ``delta (B, 2C')``
    in ``(mean, log std)``: ``(mean + d_mean, std * exp(d_logstd))``."""
    n = mean.shape[1]
    return mean + delta[:, :n, None], std * torch.exp(delta[:, n:, None])
