"""The panel's classifier families: the one module that touches scikit-learn's types.

Each family is a standardiser and a classifier that gives class probabilities per window; the rest
of msxfer sees only ``WindowClassifier.fit`` and ``.proba`` on plain arrays. Classes are weighted by
their share of windows (walks are most of Xia's frames), as the conv judge weights its loss.
"""
from __future__ import annotations

import warnings

import numpy as np

FAMILIES = ("logistic", "forest", "svm", "knn")
MIN_VARIANCE = 1e-12  # features whose training variance is below this are constant: not read


def _make(family: str, seed: int):
    from sklearn.calibration import CalibratedClassifierCV
    from sklearn.feature_selection import VarianceThreshold
    from sklearn.ensemble import RandomForestClassifier
    from sklearn.linear_model import LogisticRegression
    from sklearn.neighbors import KNeighborsClassifier
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    if family == "logistic":  # linear: a style must be a direction in the window statistics
        clf = LogisticRegression(C=0.1, max_iter=3000, class_weight="balanced", random_state=seed)
    elif family == "forest":  # axis-aligned thresholds, no notion of distance or scale
        clf = RandomForestClassifier(n_estimators=300, min_samples_leaf=2, class_weight="balanced",
                                     random_state=seed, n_jobs=1)
    elif family == "svm":  # a smooth non-linear boundary in a radial-basis kernel
        # probabilities by Platt scaling on 5 folds (sklearn's replacement of SVC(probability=True))
        clf = CalibratedClassifierCV(SVC(C=10.0, gamma="scale", class_weight="balanced", random_state=seed),
                                     ensemble=False)
    elif family == "knn":  # nearest real windows: no model at all
        clf = KNeighborsClassifier(n_neighbors=15, weights="distance")
    else:
        raise ValueError(f"unknown classifier family {family!r} (expected one of {', '.join(FAMILIES)})")
    # a feature constant in training (to float rounding: a heading-free root's turn about up) would be
    # standardised by a scale of 1e-17, and a transfer's rounding noise there read as 1e4 standard
    # deviations: it is dropped (every real feature's variance is above 1e-8)
    return make_pipeline(VarianceThreshold(MIN_VARIANCE), StandardScaler(), clf)


class WindowClassifier:
    """A classifier of window vectors ``(N, D)`` into ``classes`` integer labels ``0..K-1``."""

    def __init__(self, family: str, classes: int, seed: int = 0):
        self.family, self.classes, self.seed = family, classes, seed
        self._model = _make(family, seed)

    def fit(self, x: np.ndarray, y: np.ndarray) -> "WindowClassifier":
        """Fit on windows ``x (N, D)`` with labels ``y (N,)``; non-finite features are zeroed."""
        with warnings.catch_warnings():
            # a class with fewer windows than calibration folds (small test subsets) is expected
            warnings.filterwarnings("ignore", message=".*(least populated|Number of classes in training fold).*")
            self._model.fit(_finite(x), y)
        return self

    def proba(self, x: np.ndarray) -> np.ndarray:
        """Probabilities ``(N, classes)`` (a class absent from training gets 0)."""
        p = self._model.predict_proba(_finite(x))
        out = np.zeros((len(x), self.classes))
        out[:, self._model.classes_] = p
        return out


def _finite(x: np.ndarray) -> np.ndarray:
    return np.nan_to_num(np.asarray(x, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
