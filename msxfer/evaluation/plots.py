"""Figures of an evaluation: a t-SNE of the clips' latent statistics and joint curves over time."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..motion import Motion, world_positions
from ..fileio import atomic_path

# Joint curves a reader can follow: heights of a few end effectors and the bend of a few joints.
# Each entry: label, kind, joint names to try in order (case-insensitive substring match).
CURVES = (
    ("head height", "height", ("head",)),
    ("left hand height", "height", ("lefthand", "lhand", "l_hand")),
    ("right foot height", "height", ("rightfoot", "rfoot", "r_foot", "rightankle")),
    ("left knee bend (deg)", "bend", ("leftleg", "lknee", "l_knee", "leftknee")),
    ("right elbow bend (deg)", "bend", ("rightforearm", "relbow", "r_elbow", "rightelbow")),
    ("torso lean (deg)", "lean", ("neck", "spine1", "spine")),
)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def tsne_png(f: np.ndarray, styles: list[str], holdout: list[str], path: Path, seed: int = 0,
             title: str = "") -> None:
    """t-SNE of features ``f (N, D)`` coloured by style; held-out styles drawn as stars."""
    from sklearn.manifold import TSNE

    n = len(f)
    perplexity = float(min(30.0, max(2.0, (n - 1) / 3.0)))
    xy = TSNE(2, perplexity=perplexity, init="pca", random_state=seed).fit_transform(
        (f - f.mean(0)) / (f.std(0) + 1e-8)) if n > 3 else np.zeros((n, 2))
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    names = sorted(set(styles))
    cmap = plt.get_cmap("tab10" if len(names) <= 10 else "tab20")
    for k, s in enumerate(names):
        sel = np.array([t == s for t in styles])
        held = s in holdout
        ax.scatter(xy[sel, 0], xy[sel, 1], color=cmap(k % cmap.N), marker="*" if held else "o",
                   s=140 if held else 40, label=f"{s} (held out)" if held else s, edgecolors="k", linewidths=0.3)
    ax.set_title(title or "t-SNE of latent statistics concat(mean, std), by style")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.legend(fontsize=8, loc="best")
    _save(fig, path)


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=90)
    _plt().close(fig)


def _find(names: tuple[str, ...], keys: tuple[str, ...]) -> int | None:
    low = [n.lower() for n in names]
    for key in keys:
        for k, n in enumerate(low):
            if key in n:
                return k
    return None


def joint_curves(m: Motion) -> dict[str, np.ndarray]:
    """The ``CURVES`` of ``m`` that its joint names allow, each ``(T,)``."""
    pos = world_positions(m)
    names, parents = m.skeleton.names, m.skeleton.parents
    out = {}
    for label, kind, keys in CURVES:
        j = _find(names, keys)
        if j is None or (kind == "bend" and (parents[j] < 0 or j not in parents)):
            continue
        if kind == "height":
            out[label] = pos[:, j, 1]
        elif kind == "bend":
            child = int(np.flatnonzero(parents == j)[0])
            out[label] = _angle(pos[:, j] - pos[:, parents[j]], pos[:, child] - pos[:, j])
        else:
            out[label] = _angle(pos[:, j] - pos[:, 0], np.array([0.0, 1.0, 0.0]))
    return out


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.sum(a * b, -1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1) + 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def curves_png(content: Motion, output: Motion, title: str, path: Path) -> list[str]:
    """Joint curves of ``content`` and ``output`` over time, one panel each; returns the labels."""
    cc, co = joint_curves(content), joint_curves(output)
    labels = list(cc)
    plt = _plt()
    fig, axes = plt.subplots(len(labels), 1, figsize=(8, 1.6 * len(labels) + 0.6), sharex=True, squeeze=False)
    t = np.arange(content.n_frames) * content.frame_time
    for ax, label in zip(axes[:, 0], labels):
        ax.plot(t, cc[label], color="0.45", lw=1.4, label="content")
        ax.plot(t, co[label], color="tab:red", lw=1.2, label="output")
        ax.set_ylabel(label, fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(title, fontsize=10)
    _save(fig, path)
    return labels
