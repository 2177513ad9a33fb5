"""The person classifier of the online-SVM method (Yan, Duckett, Bellotto, IROS 2017, Sec. IV-B).

"All data are scaled to [-1, 1], generating probability outputs and using a Gaussian Radial
Basis Function kernel" with LIBSVM; "our system stores all the training samples accumulated
from the beginning and retrains the entire classifier at each new iteration" (Sec. IV-B). So a
`PersonSvm` is fitted from scratch on every sample it is given, each round:

1. a scaler to [-1, 1] is fitted on the training samples (libsvm's svm-scale);
2. optionally (C, gamma) are chosen on a small grid by cross-validated accuracy (the
   published node, in the external repository LCAS/online_learning, runs libsvm's tools/grid.py each round);
3. a C-SVC with an RBF kernel is trained (scikit-learn's `SVC`, which is libsvm), and its
   decision value is mapped to P(person) by Platt's sigmoid fitted on 5-fold cross-validated
   decision values -- what libsvm's `-b 1` does. scikit-learn 1.9 deprecates
   `SVC(probability=True)` (removed in 1.11) in favour of exactly this construction,
   `CalibratedClassifierCV(SVC(), method="sigmoid", ensemble=False)`, which is used here.

Feature layout. The model records which Table I values it was trained on: `"f1-f6"` (all 61)
when every training sample has intensity, `"f1-f5"` (the 34 intensity-free values) when none
has or `SvmParams.use_intensity` is False. A `"f1-f6"` model refuses clusters without
intensity (`ConfigError`); an `"f1-f5"` model ignores f6 when given it. A training set that
mixes both is refused.

Degenerate rounds. With one class only the model is *not trained* (`trained` False,
`untrained_reason` says why): `predict_proba` gives NaN and `is_person` False, as the
published node reports "unknown" before its first round. With fewer than
`platt_min_per_class` samples of a class, Platt's cross-validation has folds too small to
fit a sigmoid, so P(person) = 1 / (1 + exp(-k f)) of the SVM decision value f with a fixed
slope k (`fallback_logistic_slope`): it keeps P = 0.5 on the decision boundary, so
`is_person` at 0.5 agrees with the SVM's own sign.

Model files are `.npz` archives without pickles: the training samples, the scaler bounds and a
JSON header (format, version, feature names, layout, parameters, chosen C and gamma). Loading
refits the SVM on the stored samples with the stored C and gamma (libsvm and the seeded
cross-validation are deterministic), so a loaded model gives the same probabilities and can go
on learning: `np.vstack((model.training_features, new))`.
"""

from __future__ import annotations

import json
import math
import zipfile
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rrtrack.errors import ConfigError, CorruptInputError, InputNotFoundError
from rrtrack.stages.features import FEATURE_NAMES, FEATURE_SIZE, GEOMETRY_SIZE, intensity_present

if TYPE_CHECKING:  # scikit-learn (and pandas with it) is imported when a classifier is trained or used
    from sklearn.calibration import CalibratedClassifierCV
    from sklearn.svm import SVC

__all__ = ["LAYOUTS", "MODEL_FORMAT", "MODEL_VERSION", "PersonSvm", "SvmParams"]

MODEL_FORMAT = "rrtrack.person_svm"
MODEL_VERSION = 1
#: Feature layouts a model can be trained on -> number of leading Table I values it uses.
LAYOUTS: dict[str, int] = {"f1-f6": FEATURE_SIZE, "f1-f5": GEOMETRY_SIZE}


@dataclass(frozen=True, slots=True)
class SvmParams:
    """Settings of the person SVM (starting values from the published online node).

    Attributes:
        c: C of the C-SVC, the cost of a margin violation (dimensionless). Online start 8
            (LCAS/online_learning, `object3d_detector/src/object3d_detector_ol.cpp`); the starting point of the grid search.
        gamma: RBF width in 1 / (scaled feature unit)²: K(a, b) = exp(-gamma |a - b|²) on
            features scaled to [-1, 1]. Online start 0.02; the shipped offline model uses
            0.03125.
        person_probability: P(person) at or above which a cluster is a person: 0.5 online
            (the node's default), 0.7 for the offline model (`SvmParams.offline()`).
        grid_search: choose (C, gamma) each round by cross-validated accuracy, as the online
            node does with libsvm's tools/grid.py (an external script).
        grid_c: candidate C values (dimensionless), ascending; ties go to the first.
        grid_gamma: candidate gamma values, 1 / (scaled feature unit)², ascending.
        grid_folds: folds of the grid search's stratified cross-validation.
        grid_min_per_class: fewest samples of each class for a grid search; below it (c, gamma)
            are used as given.
        platt_folds: folds of the cross-validation behind Platt's sigmoid (libsvm uses 5).
        platt_min_per_class: fewest samples of each class for Platt scaling; below it the
            decision value goes through the fixed logistic below.
        fallback_logistic_slope: k in P = 1 / (1 + exp(-k f)) for the decision value f (f = ±1
            on the margin gives P = 0.88 / 0.12 with k = 2).
        balanced_class_weight: weigh C by inverse class frequency. Off: the paper keeps the
            positive:negative ratio at 1:1 by construction (Sec. IV-B), so weights would only
            matter for unbalanced sets, where they are a choice for the caller.
        clip_to_training_range: clip scaled features to [-1, 1]. Off, as libsvm's svm-scale
            and the published node: a cluster outside the training range (a 30000-point wall)
            then sits far from every support vector instead of being mistaken for the most
            extreme training sample.
        use_intensity: train on f6 when the samples have it. False forces the 34-value layout.
        random_state: seed of every cross-validation split (makes refits reproducible).
    """

    c: float = 8.0
    gamma: float = 0.02
    person_probability: float = 0.5
    grid_search: bool = True
    grid_c: tuple[float, ...] = (0.5, 2.0, 8.0, 32.0, 128.0)
    grid_gamma: tuple[float, ...] = (0.005, 0.02, 0.08, 0.32)
    grid_folds: int = 3
    grid_min_per_class: int = 10
    platt_folds: int = 5
    platt_min_per_class: int = 10
    fallback_logistic_slope: float = 2.0
    balanced_class_weight: bool = False
    clip_to_training_range: bool = False
    use_intensity: bool = True
    random_state: int = 0

    def __post_init__(self) -> None:
        for name in ("c", "gamma", "fallback_logistic_slope"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"svm.{name}", f"must be a positive number, got {value!r}")
        if not 0.0 <= self.person_probability <= 1.0:
            raise ConfigError("svm.person_probability", f"must be within [0, 1], got {self.person_probability!r}")
        for name in ("grid_c", "grid_gamma"):
            grid = getattr(self, name)
            if not grid or any(not (math.isfinite(v) and v > 0) for v in grid):
                raise ConfigError(f"svm.{name}", f"must be a non-empty list of positive numbers, got {grid!r}")
        for name in ("grid_folds", "platt_folds"):
            if getattr(self, name) < 2:
                raise ConfigError(f"svm.{name}", f"must be at least 2, got {getattr(self, name)!r}")
        if self.grid_min_per_class < self.grid_folds:
            raise ConfigError("svm.grid_min_per_class", "must be at least grid_folds")
        if self.platt_min_per_class < self.platt_folds:
            raise ConfigError("svm.platt_min_per_class", "must be at least platt_folds")

    @classmethod
    def offline(cls) -> SvmParams:
        """The shipped offline model's settings: gamma 0.03125, no grid search, P >= 0.7."""
        return cls(gamma=0.03125, person_probability=0.7, grid_search=False)


class PersonSvm:
    """RBF SVM giving P(person) for Table I feature rows, refitted fully on each `fit`.

    Args:
        params: the settings; `SvmParams()` (online start) when None.
    """

    def __init__(self, params: SvmParams | None = None) -> None:
        self.params = params if params is not None else SvmParams()
        self._samples = np.zeros((0, FEATURE_SIZE))
        self._labels = np.zeros(0, dtype=bool)
        self._reset()

    def _reset(self) -> None:
        self._layout: str | None = None
        self._scale_min: np.ndarray | None = None
        self._scale_max: np.ndarray | None = None
        self._model: SVC | CalibratedClassifierCV | None = None
        self._probability_method: str | None = None
        self._c_used: float | None = None
        self._gamma_used: float | None = None
        self._untrained_reason: str | None = "never fitted"

    # ----------------------------------------------------------------------------- state
    @property
    def trained(self) -> bool:
        """Whether the last `fit` produced a classifier."""
        return self._model is not None

    @property
    def untrained_reason(self) -> str | None:
        """Why there is no classifier (None when trained)."""
        return self._untrained_reason

    @property
    def layout(self) -> str | None:
        """`"f1-f6"` (61 values) or `"f1-f5"` (34, no intensity); None before a fit."""
        return self._layout

    @property
    def probability_method(self) -> str | None:
        """`"platt"` or `"logistic"` (too few samples for Platt); None when untrained."""
        return self._probability_method

    @property
    def c_used(self) -> float | None:
        """The C of the current classifier (grid-searched or as given)."""
        return self._c_used

    @property
    def gamma_used(self) -> float | None:
        """The gamma of the current classifier, 1 / (scaled feature unit)²."""
        return self._gamma_used

    @property
    def training_features(self) -> np.ndarray:
        """float64 (S, 61) the samples of the last fit (a copy)."""
        return self._samples.copy()

    @property
    def training_labels(self) -> np.ndarray:
        """bool (S,) True = person, for `training_features` (a copy)."""
        return self._labels.copy()

    @property
    def scale_range(self) -> tuple[np.ndarray, np.ndarray] | None:
        """float64 (D,) per-feature minimum and maximum of the training samples (D = 61 or 34)."""
        if self._scale_min is None or self._scale_max is None:
            return None
        return self._scale_min.copy(), self._scale_max.copy()

    # ----------------------------------------------------------------------------- training
    def fit(self, features: np.ndarray, labels: np.ndarray) -> PersonSvm:
        """Train from scratch on these samples (all of them: the online method keeps every one).

        Args:
            features: float64 (S, 61) Table I rows (`rrtrack.stages.features`).
            labels: (S,) bool, or integers in {0, 1} or {-1, 1}; True / 1 = person.

        Returns:
            self. When only one class is present (or no sample), `trained` is False.

        Raises:
            ConfigError: wrong shapes, non-finite geometry, labels outside those sets, or a
                mix of samples with and without intensity.
        """
        x, y = self._check_training(features, labels)
        self._fit(x, y, None)
        return self

    def _fit(self, x: np.ndarray, y: np.ndarray, fixed_c_gamma: tuple[float, float] | None) -> None:
        self._reset()
        self._samples, self._labels = x, y
        positives = int(y.sum())
        negatives = int(y.size - positives)
        if positives == 0 or negatives == 0:
            self._untrained_reason = (
                f"one class only ({positives} person, {negatives} non-person samples): an SVM needs both"
            )
            return
        self._layout = self._choose_layout(x)
        xs = self._fit_scaler(x)
        if fixed_c_gamma is not None:
            c, gamma = fixed_c_gamma
        elif self.params.grid_search and min(positives, negatives) >= self.params.grid_min_per_class:
            c, gamma = self._grid_search(xs, y)
        else:
            c, gamma = self.params.c, self.params.gamma
        self._train(xs, y, c, gamma, min(positives, negatives))

    def _check_training(self, features: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(features, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != FEATURE_SIZE:
            raise ConfigError("svm training samples", f"expected ({FEATURE_SIZE},)-feature rows, got shape {x.shape}")
        raw = np.asarray(labels)
        if raw.shape != (x.shape[0],):
            raise ConfigError("svm training labels", f"expected shape ({x.shape[0]},), got {raw.shape}")
        if raw.dtype == bool:
            y = raw.copy()
        else:
            values = set(np.unique(raw).tolist())
            if not (values <= {0, 1} or values <= {-1, 1}):
                raise ConfigError(
                    "svm training labels", f"expected booleans or labels in {{0, 1}} or {{-1, 1}}, got {sorted(values)}"
                )
            y = raw == 1
        if not np.all(np.isfinite(x[:, :GEOMETRY_SIZE])):
            raise ConfigError("svm training samples", "f1-f5 must be finite (an empty cluster has NaN features)")
        return x.copy(), y

    def _choose_layout(self, x: np.ndarray) -> str:
        if not self.params.use_intensity:
            return "f1-f5"
        present = intensity_present(x)
        if present.all():
            return "f1-f6"
        if not present.any():
            return "f1-f5"
        raise ConfigError(
            "svm training samples",
            f"{int(present.sum())} of {present.size} samples have intensity, the others not",
            "train on one sensor's samples, or set use_intensity = false to use f1-f5 only",
        )

    def _fit_scaler(self, x: np.ndarray) -> np.ndarray:
        d = LAYOUTS[self._layout or "f1-f5"]
        self._scale_min = x[:, :d].min(axis=0)
        self._scale_max = x[:, :d].max(axis=0)
        return self._scale(x)

    def _scale(self, x: np.ndarray) -> np.ndarray:
        # Like libsvm's svm-scale to [-1, 1]: lo -> -1, hi -> +1, linear between. A feature that
        # is constant over the training set carries no information and is set to 0 (svm-scale
        # writes nothing for it, which libsvm reads as 0; the published node leaves it raw).
        assert self._scale_min is not None and self._scale_max is not None
        lo, hi = self._scale_min, self._scale_max
        span = hi - lo
        varying = span > 0
        xs = np.zeros((x.shape[0], lo.size))
        xs[:, varying] = -1.0 + 2.0 * (x[:, : lo.size][:, varying] - lo[varying]) / span[varying]
        if self.params.clip_to_training_range:
            np.clip(xs, -1.0, 1.0, out=xs)
        return xs

    def _svc(self, c: float, gamma: float) -> SVC:
        from sklearn.svm import SVC

        return SVC(
            C=c,
            kernel="rbf",
            gamma=gamma,
            class_weight="balanced" if self.params.balanced_class_weight else None,
            tol=1e-3,  # libsvm's eps, as in the published node
            cache_size=256,
            random_state=self.params.random_state,
        )

    def _grid_search(self, xs: np.ndarray, y: np.ndarray) -> tuple[float, float]:
        # Cross-validated accuracy on the already scaled samples, as libsvm's tools/grid.py does on the
        # svm-scale output of the published node. Strictly better only, so ties keep the
        # earlier (smaller, smoother) candidate.
        from sklearn.model_selection import StratifiedKFold, cross_val_score

        folds = StratifiedKFold(self.params.grid_folds, shuffle=True, random_state=self.params.random_state)
        best = (-1.0, self.params.c, self.params.gamma)
        for c in self.params.grid_c:
            for gamma in self.params.grid_gamma:
                score = float(np.mean(cross_val_score(self._svc(c, gamma), xs, y, cv=folds)))
                if score > best[0]:
                    best = (score, c, gamma)
        return float(best[1]), float(best[2])

    def _train(self, xs: np.ndarray, y: np.ndarray, c: float, gamma: float, fewest: int) -> None:
        from sklearn.calibration import CalibratedClassifierCV
        from sklearn.model_selection import StratifiedKFold

        if fewest >= self.params.platt_min_per_class:
            folds = StratifiedKFold(self.params.platt_folds, shuffle=True, random_state=self.params.random_state)
            model: SVC | CalibratedClassifierCV = CalibratedClassifierCV(
                self._svc(c, gamma), method="sigmoid", cv=folds, ensemble=False
            )
            self._probability_method = "platt"
        else:
            model = self._svc(c, gamma)
            self._probability_method = "logistic"
        model.fit(xs, y)
        self._model = model
        self._c_used, self._gamma_used = float(c), float(gamma)
        self._untrained_reason = None

    # ----------------------------------------------------------------------------- use
    def predict_proba(self, features: np.ndarray) -> np.ndarray:
        """P(person) of each cluster.

        Args:
            features: float64 (C, 61) Table I rows.

        Returns:
            float64 (C,) in [0, 1]; NaN for every row when not trained, and for rows whose
            used features are not finite (an empty cluster).

        Raises:
            ConfigError: wrong shape, or the model uses intensity and some rows have none.
        """
        x = np.asarray(features, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != FEATURE_SIZE:
            raise ConfigError("svm input", f"expected ({FEATURE_SIZE},)-feature rows, got shape {x.shape}")
        out = np.full(x.shape[0], np.nan)
        if self._model is None or x.shape[0] == 0:
            return out
        d = LAYOUTS[self._layout or "f1-f5"]
        if self._layout == "f1-f6":
            geometric = np.all(np.isfinite(x[:, :GEOMETRY_SIZE]), axis=1)
            lacking = geometric & ~intensity_present(x)
            if lacking.any():
                raise ConfigError(
                    "svm model",
                    f"trained on f1-f6 (61 values, with intensity) but {int(lacking.sum())} clusters have no intensity",
                    "train on f1-f5 (SvmParams.use_intensity = false) for sensors without intensity",
                )
        usable = np.all(np.isfinite(x[:, :d]), axis=1)
        if not usable.any():
            return out
        xs = self._scale(x[usable])
        from sklearn.calibration import CalibratedClassifierCV  # loaded with the model already

        if isinstance(self._model, CalibratedClassifierCV):
            # Column of the person class, by label (libsvm's order is that of the first training
            # sample: the published node's prob_estimates[0] is P(person) only if that was one).
            column = list(self._model.classes_).index(True)
            out[usable] = self._model.predict_proba(xs)[:, column]
        else:
            decision = self._model.decision_function(xs)  # > 0 on the person side (classes_[1] = True)
            out[usable] = 1.0 / (1.0 + np.exp(-self.params.fallback_logistic_slope * decision))
        return out

    def is_person(self, features: np.ndarray) -> np.ndarray:
        """bool (C,): P(person) >= `params.person_probability` (False when untrained).

        The published node tests P > threshold; at or above is used here so that a threshold
        of 0.5 and the logistic fallback agree with the SVM's own sign on the boundary.
        """
        p = self.predict_proba(features)
        return np.nan_to_num(p, nan=-1.0) >= self.params.person_probability

    # ----------------------------------------------------------------------------- files
    def save(self, path: str | Path) -> None:
        """Write the model (samples, scaler, settings; no pickles) to an `.npz` file.

        Args:
            path: destination; written as given (no suffix is added).
        """
        header = {
            "format": MODEL_FORMAT,
            "version": MODEL_VERSION,
            "feature_names": list(FEATURE_NAMES),
            "layout": self._layout,
            "params": _params_to_json(self.params),
            "trained": self.trained,
            "untrained_reason": self._untrained_reason,
            "c_used": self._c_used,
            "gamma_used": self._gamma_used,
            "probability_method": self._probability_method,
        }
        d = LAYOUTS[self._layout] if self._layout else 0
        lo = self._scale_min if self._scale_min is not None else np.zeros(d)
        hi = self._scale_max if self._scale_max is not None else np.zeros(d)
        with open(path, "wb") as fh:
            np.savez(
                fh,
                header=np.array(json.dumps(header)),
                samples=self._samples,
                labels=self._labels,
                scale_min=lo,
                scale_max=hi,
            )

    @classmethod
    def load(cls, path: str | Path) -> PersonSvm:
        """Read a model written by `save` and refit it on its stored samples.

        Raises:
            InputNotFoundError: no such file.
            CorruptInputError: not an rrtrack person-SVM model, an unknown version, or
                contents that contradict each other.
        """
        path = Path(path)
        if not path.is_file():
            raise InputNotFoundError(path, "no such model file")
        try:
            with np.load(path, allow_pickle=False) as archive:
                arrays = {k: archive[k] for k in ("header", "samples", "labels", "scale_min", "scale_max")}
            header = json.loads(str(arrays["header"][()]))
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, UnicodeDecodeError) as exc:
            raise CorruptInputError(path, "not an rrtrack person-SVM model", f"{type(exc).__name__}: {exc}") from None
        if not isinstance(header, dict) or header.get("format") != MODEL_FORMAT:
            raise CorruptInputError(path, "not an rrtrack person-SVM model", "its header names another format")
        if header.get("version") != MODEL_VERSION:
            raise CorruptInputError(
                path, f"person-SVM model version {header.get('version')!r}", f"this rrtrack reads version {MODEL_VERSION}"
            )
        if header.get("feature_names") != list(FEATURE_NAMES):
            raise CorruptInputError(path, "person-SVM model for other features", "its feature names differ from Table I's")
        try:
            params = _params_from_json(header["params"])
            model = cls(params)
            x, y = model._check_training(arrays["samples"], arrays["labels"])
            # The round's chosen (C, gamma) are refitted as they are, not searched again.
            fixed = (float(header["c_used"]), float(header["gamma_used"])) if header.get("trained") else None
            model._fit(x, y, fixed)
        except (ConfigError, KeyError, TypeError, ValueError) as exc:
            raise CorruptInputError(path, "damaged person-SVM model", str(exc)) from None
        consistent = (
            model.trained == header.get("trained")
            and model.layout == header.get("layout")
            and model.probability_method == header.get("probability_method")
            and model.c_used == header.get("c_used")
            and model.gamma_used == header.get("gamma_used")
            and (
                not model.trained
                or (
                    np.array_equal(model._scale_min, arrays["scale_min"])
                    and np.array_equal(model._scale_max, arrays["scale_max"])
                )
            )
        )
        if not consistent:
            raise CorruptInputError(path, "damaged person-SVM model", "its samples do not reproduce its header")
        return model


def _params_to_json(params: SvmParams) -> dict[str, object]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(params).items()}


def _params_from_json(raw: object) -> SvmParams:
    if not isinstance(raw, dict):
        raise TypeError("params must be a mapping")
    known = {f.name for f in fields(SvmParams)}
    unknown = set(raw) - known
    if unknown:
        raise ValueError(f"unknown SVM parameters {sorted(unknown)}")
    return SvmParams(**{k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()})


@dataclass(frozen=True, slots=True, eq=False)
class SvmDecisions:
    """The classifier's output for the clusters of one scan.

    Attributes:
        probability: float32 (C,) P(person); NaN for clusters that failed the human-size
            filter (never classified) and while the classifier is untrained.
        person: bool (C,) probability >= the threshold.
        threshold: the person probability threshold in use.
        trained: the classifier had been trained when it judged this scan.
    """

    probability: np.ndarray
    person: np.ndarray
    threshold: float
    trained: bool

    def __len__(self) -> int:
        return int(self.probability.shape[0])
