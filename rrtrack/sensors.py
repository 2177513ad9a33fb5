"""Sensor presets: the beam geometry a stage needs to reason about a scan.

A new sensor is a preset (or a `[sensor]` config section), not a code change. Beam elevations
are listed from the top beam down; `columns` is the number of azimuth steps per revolution.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class SensorParams:
    """The `[sensor]` section: which preset, the mount height and the ranges searched."""

    # "auto": picked from the first frame (rows / rings); or a name of rrtrack.sensors.PRESETS.
    preset: str = "auto"
    # 0 = estimate the sensor height from the floor plane (by design: estimated, not assumed).
    height_m: float = 0.0
    min_range_m: float = 0.3
    # The voting method is meant for rooms; farther returns are not searched for people.
    max_range_m: float = 12.0


@dataclass(frozen=True, slots=True)
class SensorModel:
    """Geometry of a spinning multi-beam LiDAR.

    Attributes:
        name: preset name, e.g. "os1-32".
        elevations_deg: beam elevation angles, top beam first, degrees.
        columns: azimuth steps per revolution.
        rate_hz: revolutions per second.
        min_range_m / max_range_m: returns outside are dropped by the sensor.
        organized: whether the driver publishes an organized (rows x columns) cloud.
    """

    name: str
    elevations_deg: tuple[float, ...]
    columns: int
    rate_hz: float = 10.0
    min_range_m: float = 0.5
    max_range_m: float = 100.0
    organized: bool = False

    @property
    def rows(self) -> int:
        return len(self.elevations_deg)

    @property
    def elevations_rad(self) -> np.ndarray:
        return np.deg2rad(np.asarray(self.elevations_deg, np.float64))

    @property
    def max_elevation_rad(self) -> float:
        return float(np.deg2rad(max(self.elevations_deg)))

    @property
    def min_elevation_rad(self) -> float:
        return float(np.deg2rad(min(self.elevations_deg)))

    @property
    def vertical_step_rad(self) -> float:
        """Median angle between neighbouring beams (the Θ of d = 2·r·tan(Θ/2))."""
        e = np.sort(self.elevations_rad)
        return float(np.median(np.diff(e))) if e.size > 1 else float(np.deg2rad(2.0))

    @property
    def horizontal_step_rad(self) -> float:
        return 2.0 * np.pi / self.columns


def _uniform(top_deg: float, bottom_deg: float, beams: int) -> tuple[float, ...]:
    return tuple(float(v) for v in np.linspace(top_deg, bottom_deg, beams))


PRESETS: dict[str, SensorModel] = {
    # Ouster OS1-32: 33.2 deg vertical field of view, uniform beams (voting paper, section 2).
    "os1-32": SensorModel("os1-32", _uniform(16.6, -16.6, 32), 1024, 10.0, 0.8, 120.0, organized=True),
    "os1-64": SensorModel("os1-64", _uniform(16.6, -16.6, 64), 1024, 10.0, 0.8, 120.0, organized=True),
    "os1-128": SensorModel("os1-128", _uniform(22.5, -22.5, 128), 1024, 10.0, 0.5, 120.0, organized=True),
    # Velodyne VLP-16: 16 beams, +-15 deg, 2 deg apart; 0.2 deg azimuth at 10 Hz.
    "vlp-16": SensorModel("vlp-16", _uniform(15.0, -15.0, 16), 1800, 10.0, 0.4, 100.0),
    # Velodyne HDL-32E: +10.67 .. -30.67 deg, 1.33 deg apart.
    "hdl-32e": SensorModel("hdl-32e", _uniform(10.67, -30.67, 32), 2170, 10.0, 0.5, 100.0),
    # Velodyne VLP-32C: non-uniform beams (-25 .. +15 deg), approximated by its published table.
    "vlp-32c": SensorModel(
        "vlp-32c",
        (15.0, 10.333, 7.0, 4.667, 3.333, 2.333, 1.667, 1.333, 1.0, 0.667, 0.333, 0.0, -0.333, -0.667, -1.0,
         -1.333, -1.667, -2.0, -2.333, -2.667, -3.0, -3.333, -3.667, -4.0, -4.667, -5.333, -6.148, -7.254,
         -8.843, -11.31, -15.639, -25.0),
        1800, 10.0, 0.5, 200.0,
    ),
}


def preset(name: str) -> SensorModel:
    """The preset called `name` (case-insensitive; `os1_32`, `OS1-32` and `os132` all work)."""
    key = name.lower().replace("_", "-")
    if key not in PRESETS:
        key = {k.replace("-", ""): k for k in PRESETS}.get(key.replace("-", ""), key)
    if key not in PRESETS:
        from rrtrack.errors import ConfigError

        raise ConfigError("sensor.preset", f"unknown sensor preset {name!r}", "known: " + ", ".join(PRESETS))
    return PRESETS[key]


def fit_beams(elevations_rad: np.ndarray, *, resolution_deg: float = 0.1, min_share: float = 0.002) -> np.ndarray:
    """Beam elevations (top first, radians) recovered from the elevation angles of one scan.

    Used when a cloud has neither rows nor a `ring` field and no preset is given: each beam is
    a peak of the elevation histogram.
    """
    from scipy.signal import find_peaks

    e = np.rad2deg(elevations_rad[np.isfinite(elevations_rad)])
    if e.size == 0:
        return np.zeros(0)
    bins = np.arange(e.min() - resolution_deg, e.max() + 2 * resolution_deg, resolution_deg)
    hist, edges = np.histogram(e, bins)
    peaks, _ = find_peaks(hist, height=max(1, int(min_share * e.size)), distance=max(1, int(0.3 / resolution_deg)))
    centres = 0.5 * (edges[peaks] + edges[peaks + 1])
    return np.deg2rad(np.sort(centres)[::-1])
