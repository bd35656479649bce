"""Style offsets: what AdaIN changes so that a clip takes on a style without the style clip's action.

A clip's latent statistics ``f = concat(mean, log std)`` per channel carry its style and its action
at once: a kick's statistics are not a walk's, whatever the style. Plain AdaIN copies all of the
style clip's ``f``, so a walk given the statistics of an old man's kick becomes a kick (measured:
that is most of the content plain AdaIN loses). Here the statistics are modelled on the training
clips as additive in style and content (least squares),

    f  ~  mu + A[style] + B[content],

and ``A`` is each style's offset. A clip's offset is estimated from its statistics alone by a ridge
regression of ``A[style]`` on ``f`` (no labels needed at transfer time). The target of a transfer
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

RIDGE = 1e-2  # relative to the mean variance of f: a small, scale-free regularisation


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
    """A fitted offset estimator ``a(f) = (f - f_mean) @ W + a_mean`` and the styles' offsets."""

    weight: np.ndarray  # (D, D)
    f_mean: np.ndarray  # (D,)
    a_mean: np.ndarray  # (D,)
    offsets: dict[str, np.ndarray]  # style name -> A[s] (D,)

    def offset(self, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
        """Estimated style offset of a clip with latent statistics ``mean, std (C',)``."""
        return (stat_vector(mean, std) - self.f_mean) @ self.weight + self.a_mean

    def target(self, mean: np.ndarray, std: np.ndarray, offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Statistics ``(mean, std)`` of a clip ``(mean, std)`` given the style ``offset``."""
        f = stat_vector(mean, std) - self.offset(mean, std) + offset
        return split_vector(f)

    def to_payload(self) -> dict:
        t = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float64)  # noqa: E731
        return {"weight": t(self.weight), "f_mean": t(self.f_mean), "a_mean": t(self.a_mean),
                "offsets": {k: t(v) for k, v in self.offsets.items()}}

    @classmethod
    def from_payload(cls, p: dict) -> "StyleMap":
        n = lambda v: v.double().numpy() if isinstance(v, torch.Tensor) else np.asarray(v, dtype=np.float64)  # noqa: E731
        return cls(n(p["weight"]), n(p["f_mean"]), n(p["a_mean"]), {k: n(v) for k, v in p["offsets"].items()})


def fit_style_map(mean: np.ndarray, std: np.ndarray, style: np.ndarray, content: np.ndarray,
                  style_names: list[str], ridge: float = RIDGE) -> StyleMap:
    """Fit offsets and their estimator on clips with latent statistics ``mean, std (N, C')``."""
    f = stat_vector(np.asarray(mean, dtype=np.float64), np.asarray(std, dtype=np.float64))
    A = fit_offsets(f, style, content, len(style_names))
    a = A[style]
    f_mean, a_mean = f.mean(0), a.mean(0)
    fc, ac = f - f_mean, a - a_mean
    cov = fc.T @ fc / len(f)
    lam = ridge * np.trace(cov) / len(cov)
    weight = np.linalg.solve(cov + lam * np.eye(len(cov)), fc.T @ ac / len(f))
    present = set(np.unique(style).tolist())
    offsets = {name: A[k] for k, name in enumerate(style_names) if k in present}
    return StyleMap(weight, f_mean, a_mean, offsets)


def shifted_stats(mean: torch.Tensor, std: torch.Tensor, delta: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Torch form of a shift for training: latent stats ``(B, C', 1)`` moved by ``delta (B, 2C')``
    in ``(mean, log std)``: ``(mean + d_mean, std * exp(d_logstd))``."""
    n = mean.shape[1]
    return mean + delta[:, :n, None], std * torch.exp(delta[:, n:, None])
