"""A panel of judges of style and content, of different families and input representations.

A transfer counts as the target style only as far as the *worst* judge of the panel agrees: one
judge can be pleased by a change it happens to be sensitive to, several unlike judges are much
harder to please together. The panel is the conv-net judge of ``msxfer.judge`` and three
scikit-learn judges (``PANEL``), each a (representation, family) pair that shares neither with
another (``representations``, ``estimators``). Every judge is trained on the real clips of the
training split only (never on validation or test files, never on model output) and none of them is
the critic that training optimises against (``msxfer.model.critic``), so a model cannot have learnt
to please it.

A judge's clip prediction is the mean of its windows' class probabilities. Each judge is cached in
the user's cache directory (``msxfer.cache``) as a pickle (scikit-learn models have no other
portable form; the cache is the user's own and never shipped) with a fingerprint of its
specification, the training files and their labels, and the scikit-learn version. A stale or
unreadable cache is retrained.
"""
from __future__ import annotations

import hashlib
import pickle
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .. import judge as conv_judge
from ..cache import cache_file, load_or_build
from ..data import Labelled
from ..fileio import atomic_path
from ..judge import Judge, JudgeError
from ..motion import Motion
from .estimators import WindowClassifier
from .representations import window_vectors

FORMAT = "msxfer-panel-judge"
VERSION = 2  # 2: features constant in training dropped (``estimators.MIN_VARIANCE``)


@dataclass(frozen=True)
class JudgeSpec:
    """One scikit-learn judge: its name, what it sees and how it decides; all enter the fingerprint."""

    name: str
    representation: str  # representations.REPRESENTATIONS
    family: str  # estimators.FAMILIES
    why: str = ""
    train_stride: int = 4  # frames between training windows (scoring uses 8, as the conv judge)
    seed: int = 0


# Chosen on the validation split (real validation clips, style / content; docs/evaluation.md has
# the alternatives measured): every representation with every family was tried, and the
# assignment that pairs no family or representation twice with the highest ceilings kept.
PANEL = (
    JudgeSpec("pose-forest", "pose", "forest",
              "thresholds on posture and speed statistics: no notion of distance or scale"),
    JudgeSpec("rotation-logistic", "rotation", "logistic",
              "a linear read of joint angles and angular speeds: blind to positions and bone lengths"),
    JudgeSpec("spectrum-svm", "spectrum", "svm",
              "a kernel machine on the frequency content of the motion: blind to posture"),
)


@dataclass
class PanelJudge:
    """A trained scikit-learn judge: ``predict`` as ``msxfer.judge.Judge.predict``."""

    spec: JudgeSpec
    joint_names: tuple[str, ...]
    style_names: list[str]
    content_names: list[str]
    style_model: WindowClassifier
    content_model: WindowClassifier | None
    fingerprint: str
    info: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.spec.name

    def probabilities(self, motions: list[Motion]) -> tuple[np.ndarray, np.ndarray | None]:
        """Clip probabilities ``(N, styles)`` and ``(N, contents)`` (None without a content model)."""
        for m in motions:
            if m.skeleton.names != self.joint_names:
                raise JudgeError(f"judge {self.name} was trained on another skeleton "
                                 f"({len(self.joint_names)} joints, root {self.joint_names[0]})")
        wins = [window_vectors(m, self.spec.representation) for m in motions]
        owner = np.repeat(np.arange(len(motions)), [len(w) for w in wins])
        x = np.concatenate(wins) if wins else np.zeros((0, 1))
        style = _clip_mean(self.style_model.proba(x), owner, len(motions)) if wins else np.zeros((0, 0))
        content = None
        if self.content_model is not None and wins:
            content = _clip_mean(self.content_model.proba(x), owner, len(motions))
        return style, content

    def predict(self, motions: list[Motion]) -> tuple[list[str], list[str] | None]:
        """Predicted style names and content names (None without a content model) of ``motions``."""
        if not motions:
            return [], ([] if self.content_model is not None else None)
        s, c = self.probabilities(motions)
        return ([self.style_names[i] for i in s.argmax(1)],
                [self.content_names[i] for i in c.argmax(1)] if c is not None else None)


def _clip_mean(p: np.ndarray, owner: np.ndarray, n: int) -> np.ndarray:
    """Window probabilities ``(W, K)`` averaged per clip -> ``(n, K)``."""
    total = np.zeros((n, p.shape[1]))
    np.add.at(total, owner, p)
    return total / np.maximum(np.bincount(owner, minlength=n), 1)[:, None]


def fingerprint(spec: JudgeSpec, items: list[Labelled]) -> str:
    """Hash of the format, the judge's specification, scikit-learn's version and the training files."""
    import sklearn

    h = hashlib.sha256(f"{FORMAT}:{VERSION}:{sorted(asdict(spec).items())}:{sklearn.__version__}".encode())
    for it in sorted(items, key=lambda it: it.path.name):
        size = it.path.stat().st_size if it.path.exists() else -1
        h.update(f"{it.path.name}:{it.style}:{it.content}:{size}\n".encode())
    return h.hexdigest()[:16]


def train_panel_judge(spec: JudgeSpec, items: list[Labelled], motions: list[Motion]) -> PanelJudge:
    """Fit the style and content classifiers of ``spec`` on the windows of real training clips."""
    t0 = time.perf_counter()
    styles, contents = conv_judge.training_labels(items, f"judge {spec.name}")
    wins = [window_vectors(m, spec.representation, spec.train_stride) for m in motions]
    x = np.concatenate(wins)
    clip = np.repeat(np.arange(len(items)), [len(w) for w in wins])
    y_style = np.array([styles.index(items[k].style) for k in clip])
    style_model = WindowClassifier(spec.family, len(styles), spec.seed).fit(x, y_style)
    content_model = None
    if len(contents) >= 2:
        y_content = np.array([contents.index(items[k].content) if items[k].content else -1 for k in clip])
        known = y_content >= 0
        content_model = WindowClassifier(spec.family, len(contents), spec.seed).fit(x[known], y_content[known])
    info = dict(clips=len(items), windows=int(len(x)), features=int(x.shape[1]),
                seconds=round(time.perf_counter() - t0, 1))
    return PanelJudge(spec, motions[0].skeleton.names, styles, contents, style_model, content_model,
                      fingerprint(spec, items), info)


def panel_path(data_root: str | Path, spec: JudgeSpec, items: list[Labelled] | None = None) -> Path:
    """Where a judge trained on the folder ``data_root`` is cached (the user's cache directory); with
    its training ``items``, one file per training set, so that judges trained on all of a folder's
    training files and on part of them (without an exemplar bank's files) do not replace each other."""
    key = None if items is None else f"{Path(data_root).resolve() / spec.name}|{fingerprint(spec, items)}"
    return cache_file("panel", Path(data_root) / spec.name, suffix=".pkl", key=key)


def load_cached(path: Path, expected: str) -> PanelJudge | None:
    """The judge cached at ``path`` if it is readable, of this format and version, and fingerprint."""
    try:
        with open(path, "rb") as f:
            p = pickle.load(f)
    except Exception:  # absent, truncated, foreign or from another library version: stale
        return None
    if not isinstance(p, dict) or p.get("format") != FORMAT or p.get("version") != VERSION:
        return None
    judge = p.get("judge")
    if p.get("fingerprint") != expected or not isinstance(judge, PanelJudge):
        return None
    return judge


def save(judge: PanelJudge, path: Path) -> None:
    """Write atomically (a temporary file in the same folder, then a rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            pickle.dump({"format": FORMAT, "version": VERSION, "fingerprint": judge.fingerprint,
                         "judge": judge}, f)


def load_or_train(spec: JudgeSpec, path: Path | None, items: list[Labelled],
                  motions: Callable[[], list[Motion]], log: Callable[[str], None]) -> tuple[PanelJudge, str]:
    """The cached judge when its fingerprint matches, else a newly trained one (saved when possible).
    ``motions`` is called only when training is needed. Returns the judge and what happened."""
    expected = fingerprint(spec, items)

    def build() -> PanelJudge:
        log(f"judge {spec.name}: training on {len(items)} real training clips")
        return train_panel_judge(spec, items, motions())

    return load_or_build(path, lambda p: load_cached(p, expected), build, save, log, f"judge {spec.name}")


@dataclass
class Member:
    """One judge of the panel as an evaluation uses it: any object with ``predict``, ``style_names``
    and ``content_names`` (a ``PanelJudge`` or the conv net's ``Judge``), and how it was obtained."""

    name: str
    description: str
    judge: Judge | PanelJudge
    status: str
    cache: str
    fingerprint: str
    info: dict


CONV_NAME = "conv-net"
CONV_WHY = ("msxfer/judge.py: 1D convolutions over 32-frame windows of root-local positions / height and "
            "their velocities; the only neural net, and not the critic training optimises against")


def build_panel(split, conv_path: Path | None, conv_config, motions: Callable[[], list[Motion]],
                log: Callable[[str], None], specs: tuple[JudgeSpec, ...] = PANEL) -> list[Member]:
    """The conv-net judge and one judge per spec, each trained on ``split.train`` (or reused from its
    cache). ``motions`` reads the training files, called only if some judge must be trained."""
    conv, status = conv_judge.load_or_train(conv_path, split.train, motions, conv_config, log)
    members = [Member(CONV_NAME, CONV_WHY, conv, status, str(conv_path), conv.fingerprint, conv.info)]
    for spec in specs:
        path = panel_path(split.root, spec, split.train)
        judge, status = load_or_train(spec, path, split.train, motions, log)
        members.append(Member(spec.name, f"{spec.family} on {spec.representation}: {spec.why}", judge, status,
                              str(path), judge.fingerprint, judge.info))
    return members
