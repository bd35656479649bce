"""Style offsets: what AdaIN changes so that a clip takes on a style without the style clip's action.

A clip's latent statistics ``f = concat(mean, log std)`` per channel carry its style and its action
at once: a kick's statistics are not a walk's, whatever the style. Plain AdaIN copies all of the
style clip's ``f``, so a walk given the statistics of an old man's kick becomes a kick (measured:
that is most of the content plain AdaIN loses). Here the statistics of the training clips are
modelled as additive in style and action (least squares), plus what is particular to each
(style, action) cell:

    f  ~  mu + A[style] + B[action] + I[style, action],

and ``O[s, k] = A[s] + I[s, k]`` is the offset of style ``s`` as it shows in action ``k`` (an old
kick differs from a kick not as an old walk differs from a walk). ``I`` is each cell's mean residual,
shrunk in small cells. A transfer keeps the content's statistics and moves only their style part,
in the content's own action:

    f_target = f_c + O[s_target, k_c] - O[s_c, k_c].

At transfer time no label is known: two logistic regressions on ``f`` give a clip's style and action
probabilities, which weight ``O`` (``StyleMap.target``); a named style is one-hot. The style of the
content itself gives ``f_target = f_c``: the identity. Training aims AdaIN at the labelled offsets.
Measured alternatives (docs/tried.md): one offset per style, ignoring the action (``A`` only),
reached 73% style against 82%; a ridge regression of ``A`` on ``f`` shrinks the offsets (67%).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

SHRINK = 2.0  # clips: a (style, action) cell of n clips keeps n / (n + SHRINK) of its own residual


def stat_vector(mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    """``(..., C')`` mean and std -> ``(..., 2C')`` ``concat(mean, log std)``."""
    return np.concatenate([mean, np.log(std)], axis=-1)


def split_vector(f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of ``stat_vector``: ``(mean, std)``."""
    n = f.shape[-1] // 2
    return f[..., :n], np.exp(f[..., n:])


def _additive(f: np.ndarray, style: np.ndarray, content: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least squares ``f ~ mu + A[style] + B[content]``: (offsets of the styles present, in sorted
    order, centred; fitted values ``(N, D)``)."""
    present, groups = np.unique(style), np.unique(content)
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
    return a - a.mean(axis=0), design @ coef


def fit_offsets(f: np.ndarray, style: np.ndarray, content: np.ndarray, n_styles: int) -> np.ndarray:
    """Least-squares style offsets ``A (n_styles, D)`` of ``f ~ mu + A[style] + B[content]`` over clips
    ``f (N, D)``; ``content`` -1 (unknown) is one more content group. Offsets are centred over the
    styles present (sum zero), so only their differences matter; an absent style gets zeros."""
    f = np.asarray(f, dtype=np.float64)
    a, _ = _additive(f, style, content)
    out = np.zeros((n_styles, f.shape[1]))
    out[np.unique(style)] = a
    return out


def fit_action_offsets(f: np.ndarray, style: np.ndarray, content: np.ndarray, n_styles: int,
                       n_actions: int, shrink: float = SHRINK) -> np.ndarray:
    """Per-action style offsets ``O (n_styles, n_actions + 1, D)``: ``A[s]`` plus the mean residual of
    the additive fit over the clips of style ``s`` and action ``k`` (an old kick is not an old walk),
    shrunk towards zero in small cells by ``n / (n + shrink)``. The last slot, for an unknown action
    (label -1), is ``A`` alone, so ``O[s, label]`` indexes it directly."""
    f = np.asarray(f, dtype=np.float64)
    a, fitted = _additive(f, style, content)
    A = np.zeros((n_styles, f.shape[1]))
    A[np.unique(style)] = a
    out = np.repeat(A[:, None], n_actions + 1, axis=1)
    resid = f - fitted
    for s in np.unique(style):
        for k in range(n_actions):
            cell = (style == s) & (content == k)
            n = int(cell.sum())
            if n:
                out[s, k] += resid[cell].mean(0) * n / (n + shrink)
    return out


@dataclass
class StyleMap:
    """The styles' per-action offsets and label-free estimators of a clip's style and action.

    Two multinomial logistic regressions on the standardised ``f`` give a clip's style
    probabilities ``p(f)`` and action probabilities ``q(f)``. Restyling a content ``f_c`` with style
    weights ``w`` (a style clip's ``p(f_s)``, or one-hot for a named style) moves it by
    ``sum_k q_k(f_c) (w - p(f_c)) @ O[:, k]``: the style change as it shows in the content's own
    action. A clip of a style the model never saw gets a mixture of the known styles (the nearest it
    can express). Without action labels there is one action and ``O`` is ``A``."""

    f_mean: np.ndarray  # (D,)
    f_std: np.ndarray  # (D,)
    classes: list[str]  # (K,) styles present in training, the rows of coef and cells
    coef: np.ndarray  # (K, D)
    intercept: np.ndarray  # (K,)
    actions: list[str]  # (M,) actions present in training; empty without action labels
    action_coef: np.ndarray  # (M, D) (or (0, D))
    action_intercept: np.ndarray  # (M,)
    cells: np.ndarray  # (K, max(M, 1), D) per-action style offsets

    def _z(self, f: np.ndarray) -> np.ndarray:
        return (f - self.f_mean) / self.f_std

    def probabilities(self, f: np.ndarray) -> np.ndarray:
        """Style probabilities ``(K,)`` of a clip's ``f (D,)``."""
        return _softmax(self.coef @ self._z(f) + self.intercept)

    def action_probabilities(self, f: np.ndarray) -> np.ndarray:
        """Action probabilities ``(max(M, 1),)`` of a clip's ``f (D,)``."""
        if not self.actions:
            return np.ones(1)
        return _softmax(self.action_coef @ self._z(f) + self.action_intercept)

    def weights(self, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
        """Style weights ``(K,)`` of a clip with latent statistics ``mean, std (C',)``."""
        return self.probabilities(stat_vector(mean, std))

    def offset(self, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
        """A clip's estimated style offset ``(D,)`` (its style weights on the offsets averaged over
        actions): where it sits along the style directions, for measuring separation."""
        return self.weights(mean, std) @ self.cells.mean(axis=1)

    def named(self, name: str) -> np.ndarray:
        """Style weights of a named style (one-hot)."""
        w = np.zeros(len(self.classes))
        w[self.classes.index(name)] = 1.0
        return w

    def target(self, mean: np.ndarray, std: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Statistics ``(mean, std)`` of a clip ``(mean, std)`` restyled with style ``weights``."""
        f = stat_vector(mean, std)
        q = self.action_probabilities(f)
        move = np.einsum("k,s,skd->d", q, weights - self.probabilities(f), self.cells)
        return split_vector(f + move)

    def to_payload(self) -> dict:
        t = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float64))  # noqa: E731
        return {"f_mean": t(self.f_mean), "f_std": t(self.f_std), "classes": list(self.classes),
                "coef": t(self.coef), "intercept": t(self.intercept), "actions": list(self.actions),
                "action_coef": t(self.action_coef), "action_intercept": t(self.action_intercept),
                "cells": t(self.cells)}

    @classmethod
    def from_payload(cls, p: dict) -> "StyleMap":
        n = lambda v: v.double().numpy() if isinstance(v, torch.Tensor) else np.asarray(v, dtype=np.float64)  # noqa: E731
        return cls(n(p["f_mean"]), n(p["f_std"]), list(p["classes"]), n(p["coef"]), n(p["intercept"]),
                   list(p["actions"]), n(p["action_coef"]), n(p["action_intercept"]), n(p["cells"]))


def _softmax(logits: np.ndarray) -> np.ndarray:
    e = np.exp(logits - logits.max())
    return e / e.sum()


def _logistic(z: np.ndarray, labels: np.ndarray, c: float, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Multinomial logistic regression: (coef (K, D), intercept (K,), classes (K,))."""
    from sklearn.linear_model import LogisticRegression

    clf = LogisticRegression(C=c, max_iter=5000, random_state=seed).fit(z, labels)
    coef, intercept = clf.coef_, clf.intercept_
    if len(clf.classes_) == 2:  # sklearn gives one row for two classes: logits (-z/2, z/2) softmax alike
        coef, intercept = np.stack([-coef[0] / 2, coef[0] / 2]), np.array([-intercept[0] / 2, intercept[0] / 2])
    return coef, intercept, clf.classes_


def fit_style_map(mean: np.ndarray, std: np.ndarray, style: np.ndarray, content: np.ndarray,
                  style_names: list[str], content_names: list[str] | None = None, c: float = 1.0,
                  seed: int = 0) -> StyleMap:
    """Fit per-action offsets and the two estimators on clips with latent statistics
    ``mean, std (N, C')`` (``c``: inverse regularisation strength of the logistic regressions)."""
    f = stat_vector(np.asarray(mean, dtype=np.float64), np.asarray(std, dtype=np.float64))
    if len(np.unique(style)) < 2:
        raise ValueError("style offsets need clips of at least two styles")
    f_mean, f_std = f.mean(0), f.std(0) + 1e-8
    z = (f - f_mean) / f_std
    coef, intercept, s_cls = _logistic(z, style, c, seed)
    known = content >= 0
    content_names = content_names or []
    if content_names and len(np.unique(content[known])) >= 2:
        a_coef, a_int, a_cls = _logistic(z[known], content[known], c, seed)
        cells_all = fit_action_offsets(f, style, content, len(style_names), len(content_names))
        cells = cells_all[s_cls][:, a_cls]
        actions = [content_names[k] for k in a_cls]
    else:  # no action labels: one action, the additive offsets
        a_coef, a_int, actions = np.zeros((0, f.shape[1])), np.zeros(0), []
        cells = fit_offsets(f, style, content, len(style_names))[s_cls][:, None]
    return StyleMap(f_mean, f_std, [style_names[k] for k in s_cls], coef, intercept, actions, a_coef, a_int, cells)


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
