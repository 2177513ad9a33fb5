"""Background model in the range image, learned without a prior map (voting paper 3.1).

Per pixel, the background range is the median of the first `learn_frames` scans, leaving out
pixels that the classifiers put on a person in those scans (the voting method: objects the shape
and the normals both call one) -- so a person standing in the room
while the model is learned is not baked into it (their pixels stay "unknown" and every return
there is foreground; the model remembers them as `person_while_learning`). A point is foreground
when it is nearer than the background of its pixel and of its azimuth neighbours by more than a
range-dependent margin.

Afterwards the model adapts slowly: a pixel whose return stays at one new range for
`adapt_after_s` seconds (a chair moved and left) takes that range as background -- unless the
pixel is protected, i.e. inside a tracked person's box, so people who stop and stand keep their
track.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rrtrack.kernels.image import nearer_than_model


@dataclass(frozen=True, slots=True)
class BackgroundParams:
    """The `[background]` section: learning, the foreground margin and slow adaptation.

    The first eight fields are BackgroundModel's arguments of the same names.
    """

    # Reference code learns from 4 scans (frames 6-9). Measured here: 4 beats 10 and 20 on the
    # simulated cases (people are tracked sooner; the person exclusion keeps them out anyway),
    # and only these scans run the classifiers on the whole cloud, which is what p99 time sees.
    learn_frames: int = 4
    margin_m: float = 0.15
    margin_per_m: float = 0.01
    neighbour_cols: int = 1
    adapt_after_s: float = 20.0
    adapt_tolerance_m: float = 0.1
    max_excluded_share: float = 0.25
    adapt_unknown_after_s: float = 3.0
    # Adaptation every N scans (with their summed time) saves ~0.5 ms a scan, but a pixel
    # sampled every N scans looks steadier than it is: measured on sim case 5, N = 5 lets slow
    # movers be absorbed (F1 0.84 -> 0.81). Default: every scan.
    adapt_every_frames: int = 1
    # Inside the tracker's predicted ROIs the foreground margin is scaled by this.
    predicted_margin_scale: float = 0.4


class BackgroundModel:
    """Per-pixel background ranges with learning and slow adaptation.

    Args:
        shape: (rows, cols) of the range image.
        learn_frames: scans to learn from.
        margin_m, margin_per_m: foreground margin = margin_m + margin_per_m * range.
        neighbour_cols: azimuth neighbours considered on each side.
        adapt_after_s: how long a new range must persist before it becomes background.
        adapt_tolerance_m: ranges within this are "the same" for adaptation.
        max_excluded_share: pixels on a person in more than this share of the learning scans
            stay unknown (foreground) instead of taking the median of the remaining scans.
        adapt_unknown_after_s: an unknown pixel (nothing learned there) takes a range that
            persists this long -- much sooner than a known one, since there is nothing to keep.
    """

    def __init__(
        self,
        shape: tuple[int, int],
        *,
        learn_frames: int,
        margin_m: float,
        margin_per_m: float,
        neighbour_cols: int,
        adapt_after_s: float,
        adapt_tolerance_m: float,
        max_excluded_share: float = 0.25,
        adapt_unknown_after_s: float = 3.0,
    ) -> None:
        self.shape = shape
        self.learn_frames = learn_frames
        self.margin_m = margin_m
        self.margin_per_m = margin_per_m
        self.neighbour_cols = neighbour_cols
        self.adapt_after_s = adapt_after_s
        self.adapt_tolerance_m = adapt_tolerance_m
        self.max_excluded_share = max_excluded_share
        self.adapt_unknown_after_s = adapt_unknown_after_s
        self._stack: list[np.ndarray] = []
        self.model_m = np.full(shape, np.inf, np.float32)
        self._candidate = np.full(shape, np.nan, np.float32)
        self._age_s = np.zeros(shape, np.float32)
        # Pixels left unknown because a person covered them in the learning scans, until they
        # adapt: whatever stands there now was there from the start.
        self.person_while_learning = np.zeros(shape, bool)
        self.learned = False
        self.adapted_pixels = 0  # pixels changed by adaptation on the last frame

    @property
    def frames_seen(self) -> int:
        return len(self._stack)

    def learn(self, image_m: np.ndarray, person_pixels: np.ndarray) -> None:
        """Add one scan (nearest range per pixel, +inf where none) to the learning set.

        Args:
            image_m: float32 (rows, cols).
            person_pixels: bool (rows, cols) pixels on objects classified as people.
        """
        frame = image_m.copy()
        frame[person_pixels] = np.nan
        self._stack.append(frame)
        if len(self._stack) >= self.learn_frames:
            stack = np.stack(self._stack)
            # A pixel that was on a person in a good share of the scans has not shown its
            # background often enough to trust the rest: it stays unknown.
            excluded = np.isnan(stack).mean(axis=0) > self.max_excluded_share
            with np.errstate(all="ignore"):
                import warnings

                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN pixels: unknown
                    median = np.nanmedian(stack, axis=0)
            self.model_m = np.where(np.isnan(median) | excluded, np.inf, median).astype(np.float32)
            self.person_while_learning = excluded
            self._stack = []
            self.learned = True

    def margin(self, range_m: np.ndarray, *, scale: float = 1.0) -> np.ndarray:
        return (scale * (self.margin_m + self.margin_per_m * range_m)).astype(np.float32)

    def foreground(self, row: np.ndarray, col: np.ndarray, range_m: np.ndarray, *, margin_scale: float = 1.0) -> np.ndarray:
        """bool (N,): points nearer than the background (all points before learning ends)."""
        if not self.learned:
            return np.ones(row.shape[0], bool)
        return nearer_than_model(row, col, range_m, self.model_m, self.margin(range_m, scale=margin_scale),
                                 neighbours=self.neighbour_cols)

    def adapt(self, image_m: np.ndarray, protected: np.ndarray, dt_s: float) -> None:
        """One step of slow adaptation from this scan's range image.

        Args:
            image_m: float32 (rows, cols) nearest range per pixel (+inf for no return).
            protected: bool (rows, cols) pixels that must not adapt (tracked people).
            dt_s: time since the previous scan.
        """
        if not self.learned:
            return
        tol = self.adapt_tolerance_m
        with np.errstate(invalid="ignore"):  # inf - inf where both have no return: handled below
            self._adapt(image_m, protected, dt_s, tol)

    def _adapt(self, image_m: np.ndarray, protected: np.ndarray, dt_s: float, tol: float) -> None:
        both_inf = np.isinf(image_m) & np.isinf(self.model_m)
        matches_model = both_inf | (np.abs(image_m - self.model_m) <= tol + self.margin_per_m * np.minimum(image_m, 50))
        same_as_candidate = (np.isinf(image_m) & np.isinf(self._candidate)) | (np.abs(image_m - self._candidate) <= tol)
        self._age_s = np.where(same_as_candidate & ~matches_model & ~protected, self._age_s + dt_s, 0.0).astype(np.float32)
        restart = ~same_as_candidate | matches_model | protected
        self._candidate = np.where(restart, image_m, self._candidate).astype(np.float32)
        ripe = self._age_s >= np.where(np.isinf(self.model_m), self.adapt_unknown_after_s, self.adapt_after_s)
        self.adapted_pixels = int(ripe.sum())
        if self.adapted_pixels:
            self.model_m = np.where(ripe, self._candidate, self.model_m).astype(np.float32)
            self.person_while_learning &= ~ripe
            self._age_s[ripe] = 0.0
