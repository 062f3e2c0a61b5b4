"""Hardware calibration: AOD frequency map, SLM optics and motion parameters.

``Calibration()`` gives documented defaults that cover a 100 um field (the
default 20x20 array at 5 um spacing spans 95 um):

- AOD: 100 MHz at the field centre on both axes, 0.4 MHz/um, band 75-125 MHz
  per axis (so +/-62.5 um on each axis), sampled at 625 MS/s.
- SLM: 1024x1024 pixels, 12.5 um pitch, 850 nm, 12 mm effective focal length
  (a 12.8 mm aperture at NA ~ 0.5: diffraction-limited spots of ~1 um),
  8 bit; focal-plane field lambda f / pitch = 816 um.
- Motion (Schymik et al. 2020): 0.1 um/us (100 nm/us) transport speed, 300 us
  pick-up plus 300 us release amplitude ramps (600 us in all).

In a TOML config it is the optional ``[calibration]`` section, with the
subsections ``[calibration.aod]``, ``[calibration.slm]`` and
``[calibration.motion]``; every key is optional.

The AOD map is affine, per axis: ``freq_mhz = center_freq_mhz + mhz_per_um @
(position_um - offset_um)``; a non-diagonal ``mhz_per_um`` absorbs a rotation
between the AOD axes and the trap coordinates. :meth:`Calibration.mhz_to_um`
inverts it, so um -> MHz -> um round trips are exact to floating-point rounding.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from tweezer_opt.errors import BandLimitError, CalibrationError

__all__ = [
    "AXES",
    "AmplitudeFlattening",
    "AodCalibration",
    "Calibration",
    "MotionCalibration",
    "RampShape",
    "SlmCalibration",
    "TransportProfile",
]

AXES = ("x", "y")
"""AOD axis names, in the order used by every per-axis array."""

TransportProfile = Literal["minimum_jerk", "linear", "sine"]
"""Position profile along one straight segment (minimum-jerk starts and ends at rest)."""

RampShape = Literal["minimum_jerk", "linear", "sine"]
"""Shape of the pick-up and release amplitude ramps."""

Pair = tuple[float, float]
_BAND_SLACK_MHZ = 1e-9  # rounding slack on band edges
Matrix2 = tuple[tuple[float, float], tuple[float, float]]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _check_positive(owner: str, **values: float | None) -> None:
    for name, value in values.items():
        if value is not None and not (math.isfinite(value) and value > 0):
            raise CalibrationError(f"{owner}.{name} must be a positive number, got {value!r}")


def _check_finite(owner: str, name: str, values: Any) -> None:
    if not np.all(np.isfinite(np.asarray(values, dtype=float))):
        raise CalibrationError(f"{owner}.{name} must be finite, got {values!r}")


class MotionCalibration(_Section):
    """Motion of the moving (AOD) tweezer.

    Attributes:
        speed_um_per_us: Mean transport speed of a carried atom along each
            straight segment (paper: 100 nm/us = 0.1 um/us).
        travel_speed_um_per_us: Mean speed of the empty tweezer between the
            release of one move and the pick-up of the next; ``None`` uses
            ``speed_um_per_us``.
        pickup_ramp_s: Duration of the amplitude ramp-up at the source trap.
        release_ramp_s: Duration of the amplitude ramp-down at the destination.
        ramp_shape: Shape of both amplitude ramps.
        transport_profile: Position profile along each straight segment; the
            segment lasts ``length / speed`` whatever the profile.
    """

    speed_um_per_us: float = 0.1
    travel_speed_um_per_us: float | None = None
    pickup_ramp_s: float = 300e-6
    release_ramp_s: float = 300e-6
    ramp_shape: RampShape = "sine"
    transport_profile: TransportProfile = "minimum_jerk"

    @model_validator(mode="after")
    def _check(self) -> MotionCalibration:
        _check_positive(
            "motion",
            speed_um_per_us=self.speed_um_per_us,
            travel_speed_um_per_us=self.travel_speed_um_per_us,
        )
        for name in ("pickup_ramp_s", "release_ramp_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise CalibrationError(f"motion.{name} must be >= 0 seconds, got {value!r}")
        return self

    @property
    def speed_um_per_s(self) -> float:
        """Transport speed in um/s."""
        return self.speed_um_per_us * 1e6

    @property
    def travel_speed_um_per_s(self) -> float:
        """Empty-tweezer travel speed in um/s."""
        speed = self.travel_speed_um_per_us or self.speed_um_per_us
        return speed * 1e6


class AmplitudeFlattening(_Section):
    """RF gain versus frequency that flattens the AOD diffraction efficiency.

    The waveform amplitude of a tone at ``f`` is its nominal amplitude times
    ``gain(f)``, linearly interpolated in the table (constant beyond its ends).

    Attributes:
        freq_mhz: Strictly increasing table frequencies (at least two).
        gain: Positive gain at each table frequency.
    """

    freq_mhz: list[float]
    gain: list[float]

    @model_validator(mode="after")
    def _check(self) -> AmplitudeFlattening:
        f = np.asarray(self.freq_mhz, dtype=float)
        g = np.asarray(self.gain, dtype=float)
        if f.size < 2 or f.size != g.size:
            raise CalibrationError(
                "aod.flattening needs freq_mhz and gain of the same length >= 2, got "
                f"{f.size} frequencies and {g.size} gains"
            )
        _check_finite("aod.flattening", "freq_mhz", f)
        if np.any(np.diff(f) <= 0):
            raise CalibrationError(
                f"aod.flattening.freq_mhz must be strictly increasing, got {self.freq_mhz}"
            )
        if not np.all(np.isfinite(g)) or np.any(g <= 0):
            raise CalibrationError(f"aod.flattening.gain must be positive, got {self.gain}")
        return self

    def gain_at(self, freq_mhz: np.ndarray | float) -> np.ndarray:
        """The gain at ``freq_mhz`` (any shape)."""
        return np.asarray(np.interp(freq_mhz, self.freq_mhz, self.gain))


class AodCalibration(_Section):
    """The 2D acousto-optic deflector driving the moving tweezer.

    Attributes:
        center_freq_mhz: (x, y) frequencies at ``offset_um``.
        mhz_per_um: 2x2 matrix, row = AOD axis, column = trap coordinate.
        offset_um: Trap-plane point that ``center_freq_mhz`` reaches.
        band_x_mhz: (low, high) usable band of the x deflector.
        band_y_mhz: (low, high) usable band of the y deflector.
        tone_amplitude: Amplitude of each tone while holding an atom, as a
            fraction of the DAC full scale (before flattening).
        max_amplitude: Limit on the summed tone amplitudes of one axis after
            flattening (fraction of full scale).
        flattening: Optional gain table versus frequency.
        sample_rate_hz: Sample rate of the waveform generator.
        min_tone_spacing_um: Least distance, in the trap plane, between two
            neighbouring tones of one axis while they are on (closer tones beat
            and distort the tweezers); ``None``: the layout's minimal passing
            distance. Multi-tone compilation (:func:`~tweezer_opt.hardware.
            multitone.compile_batches`) checks it at every waypoint.
    """

    center_freq_mhz: Pair = (100.0, 100.0)
    mhz_per_um: Matrix2 = ((0.4, 0.0), (0.0, 0.4))
    offset_um: Pair = (0.0, 0.0)
    band_x_mhz: Pair = (75.0, 125.0)
    band_y_mhz: Pair = (75.0, 125.0)
    tone_amplitude: float = 0.8
    max_amplitude: float = 1.0
    flattening: AmplitudeFlattening | None = None
    sample_rate_hz: float = 625e6
    min_tone_spacing_um: float | None = None

    @model_validator(mode="after")
    def _check(self) -> AodCalibration:
        _check_finite("aod", "center_freq_mhz", self.center_freq_mhz)
        _check_finite("aod", "mhz_per_um", self.mhz_per_um)
        _check_finite("aod", "offset_um", self.offset_um)
        _check_positive(
            "aod",
            tone_amplitude=self.tone_amplitude,
            max_amplitude=self.max_amplitude,
            sample_rate_hz=self.sample_rate_hz,
            min_tone_spacing_um=self.min_tone_spacing_um,
        )
        if self.max_amplitude > 1:
            raise CalibrationError(
                f"aod.max_amplitude is a fraction of the DAC full scale and must be <= 1, "
                f"got {self.max_amplitude}"
            )
        matrix = np.asarray(self.mhz_per_um, dtype=float)
        if abs(np.linalg.det(matrix)) < 1e-12 * max(1.0, float(np.abs(matrix).max()) ** 2):
            raise CalibrationError(f"aod.mhz_per_um must be invertible, got {self.mhz_per_um}")
        nyquist_mhz = self.sample_rate_hz / 2e6
        for axis, (low, high) in zip(AXES, (self.band_x_mhz, self.band_y_mhz), strict=True):
            if not (math.isfinite(low) and math.isfinite(high) and 0 < low < high):
                raise CalibrationError(
                    f"aod.band_{axis}_mhz must be (low, high) with 0 < low < high, "
                    f"got ({low}, {high})"
                )
            if high >= nyquist_mhz:
                raise CalibrationError(
                    f"aod.band_{axis}_mhz upper edge {high} MHz is not below the Nyquist "
                    f"frequency {nyquist_mhz:g} MHz of sample_rate_hz={self.sample_rate_hz:g}"
                )
        if self.tone_amplitude * self.gain_at(np.asarray(self.center_freq_mhz)).max() > (
            self.max_amplitude * (1 + 1e-12)
        ):
            raise CalibrationError(
                f"aod.tone_amplitude={self.tone_amplitude} exceeds "
                f"max_amplitude={self.max_amplitude} at the centre frequency"
            )
        return self

    @property
    def band_mhz(self) -> np.ndarray:
        """(2, 2) array: row = axis (x, y), columns = (low, high)."""
        return np.array([self.band_x_mhz, self.band_y_mhz], dtype=float)

    def gain_at(self, freq_mhz: np.ndarray | float) -> np.ndarray:
        """Flattening gain at ``freq_mhz`` (ones without a table)."""
        if self.flattening is None:
            return np.ones_like(np.asarray(freq_mhz, dtype=float))
        return self.flattening.gain_at(freq_mhz)


class SlmCalibration(_Section):
    """The spatial light modulator that makes the static traps.

    The SLM sits in the back focal plane of a lens of effective focal length
    ``focal_length_mm``; a trap at focal-plane position ``u`` (um, SLM frame)
    has normalised spatial frequency ``kxy = u / f`` (slmsuite's ``"kxy"``
    unit, radians in the small-angle limit). The SLM frame is
    ``u = focal_matrix @ (position_um - zero_order_um)``.

    Attributes:
        shape_px: (rows, cols) of SLM pixels.
        pitch_um: Pixel pitch.
        wavelength_um: Trapping-light wavelength.
        focal_length_mm: Effective focal length from the SLM to the trap plane.
        bit_depth: Grey levels are ``0 .. 2**bit_depth - 1`` for a 2 pi phase.
        focal_matrix: 2x2 map from trap-plane um to SLM focal-plane um (rotation,
            flips, magnification); identity by default.
        zero_order_um: Trap-plane position of the undiffracted (zero) order.
    """

    shape_px: tuple[int, int] = (1024, 1024)
    pitch_um: float = 12.5
    wavelength_um: float = 0.85
    focal_length_mm: float = 12.0
    bit_depth: int = 8
    focal_matrix: Matrix2 = ((1.0, 0.0), (0.0, 1.0))
    zero_order_um: Pair = (0.0, 0.0)

    @model_validator(mode="after")
    def _check(self) -> SlmCalibration:
        if len(self.shape_px) != 2 or min(self.shape_px) < 8:
            raise CalibrationError(
                f"slm.shape_px must be (rows, cols) of at least 8 pixels, got {self.shape_px}"
            )
        _check_positive(
            "slm",
            pitch_um=self.pitch_um,
            wavelength_um=self.wavelength_um,
            focal_length_mm=self.focal_length_mm,
        )
        if not 1 <= self.bit_depth <= 16:
            raise CalibrationError(f"slm.bit_depth must be 1..16, got {self.bit_depth}")
        _check_finite("slm", "focal_matrix", self.focal_matrix)
        _check_finite("slm", "zero_order_um", self.zero_order_um)
        if abs(np.linalg.det(np.asarray(self.focal_matrix, dtype=float))) < 1e-12:
            raise CalibrationError(f"slm.focal_matrix must be invertible, got {self.focal_matrix}")
        return self

    @property
    def focal_length_um(self) -> float:
        """Effective focal length in um."""
        return self.focal_length_mm * 1e3

    @property
    def field_um(self) -> float:
        """Full width of the addressable focal-plane field, ``lambda f / pitch``."""
        return self.wavelength_um * self.focal_length_um / self.pitch_um

    def um_to_kxy(self, positions_um: Any) -> np.ndarray:
        """Trap-plane positions (..., 2) -> normalised spatial frequencies (..., 2)."""
        r = np.asarray(positions_um, dtype=float) - np.asarray(self.zero_order_um)
        u = r @ np.asarray(self.focal_matrix, dtype=float).T
        return u / self.focal_length_um

    def kxy_to_um(self, kxy: Any) -> np.ndarray:
        """Inverse of :meth:`um_to_kxy`."""
        u = np.asarray(kxy, dtype=float) * self.focal_length_um
        r = np.linalg.solve(np.asarray(self.focal_matrix, dtype=float), u.reshape(-1, 2).T).T
        return r.reshape(np.shape(u)) + np.asarray(self.zero_order_um)


class Calibration(_Section):
    """Everything the hardware backend needs to turn plans into signals.

    Example:
        >>> cal = Calibration()
        >>> cal.um_to_mhz([[10.0, -5.0]]).round(6).tolist()
        [[104.0, 98.0]]
        >>> cal.mhz_to_um(cal.um_to_mhz([[10.0, -5.0]])).round(9).tolist()
        [[10.0, -5.0]]
    """

    aod: AodCalibration = Field(default_factory=AodCalibration)
    slm: SlmCalibration = Field(default_factory=SlmCalibration)
    motion: MotionCalibration = Field(default_factory=MotionCalibration)

    # -------------------------------------------------------------- AOD map
    def um_to_mhz(self, positions_um: Any) -> np.ndarray:
        """Trap-plane positions (..., 2) in um -> AOD frequencies (..., 2) in MHz (x, y)."""
        r = np.asarray(positions_um, dtype=float) - np.asarray(self.aod.offset_um)
        return r @ np.asarray(self.aod.mhz_per_um, dtype=float).T + np.asarray(
            self.aod.center_freq_mhz
        )

    def mhz_to_um(self, freq_mhz: Any) -> np.ndarray:
        """AOD frequencies (..., 2) in MHz -> trap-plane positions (..., 2) in um."""
        f = np.asarray(freq_mhz, dtype=float)
        df = (f - np.asarray(self.aod.center_freq_mhz)).reshape(-1, 2)
        r = np.linalg.solve(np.asarray(self.aod.mhz_per_um, dtype=float), df.T).T
        return r.reshape(f.shape) + np.asarray(self.aod.offset_um)

    def out_of_band(self, freq_mhz: Any) -> tuple[int, int, int] | None:
        """First out-of-band value of a (..., 2) frequency array.

        Returns:
            ``(flat index, axis, number of offending values)`` or ``None``.
        """
        f = np.asarray(freq_mhz, dtype=float).reshape(-1, 2)
        band = self.aod.band_mhz
        for axis in range(2):
            low, high = band[axis]
            bad = np.flatnonzero(
                ~((f[:, axis] >= low - _BAND_SLACK_MHZ) & (f[:, axis] <= high + _BAND_SLACK_MHZ))
            )
            if bad.size:
                return int(bad[0]), axis, int(bad.size)
        return None

    def check_band(self, freq_mhz: Any, what: str = "frequency") -> None:
        """Raise :class:`BandLimitError` if any (..., 2) frequency pair leaves the band.

        Args:
            freq_mhz: (..., 2) array of (x, y) frequencies.
            what: Names the offending item in the message, e.g. ``"keyframe"``.
        """
        f = np.asarray(freq_mhz, dtype=float).reshape(-1, 2)
        found = self.out_of_band(f)
        if found is not None:
            k, axis, count = found
            raise BandLimitError(self._band_message(what, k, axis, f[k, axis], count))

    def check_positions(self, positions_um: Any, what: str = "trap") -> np.ndarray:
        """Map positions to MHz and check the band; returns the (..., 2) frequencies.

        Raises:
            BandLimitError: A position is outside the AOD field; the message names
                its index, its position in um and the frequency it needs.
        """
        r = np.asarray(positions_um, dtype=float)
        f = self.um_to_mhz(r)
        found = self.out_of_band(f)
        if found is not None:
            k, axis, count = found
            where = r.reshape(-1, 2)[k].tolist()
            raise BandLimitError(
                self._band_message(f"{what}", k, axis, f.reshape(-1, 2)[k, axis], count)
                + f"; {what} {k} is at {where} um"
            )
        return f

    def _band_message(self, what: str, k: int, axis: int, value: float, count: int) -> str:
        low, high = self.aod.band_mhz[axis]
        return (
            f"{what} {k} needs {AXES[axis]} = {value:.6g} MHz, outside the AOD band "
            f"[{low:g}, {high:g}] MHz ({count} value(s) out of band)"
        )

    @property
    def field_um(self) -> np.ndarray:
        """(2, 2) AOD-reachable box in trap coordinates for a diagonal map: rows x, y; (lo, hi).

        For a non-diagonal ``mhz_per_um`` this is the box spanned by the band
        corners mapped back to um (the reachable region itself is a parallelogram).
        """
        band = self.aod.band_mhz
        corners = np.array([[band[0, i], band[1, j]] for i in (0, 1) for j in (0, 1)])
        r = self.mhz_to_um(corners)
        return np.stack([r.min(axis=0), r.max(axis=0)], axis=1)
