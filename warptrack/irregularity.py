"""Vertical track irregularity: the US FRA profile PSD, seeded random profiles, test profiles.

Convention (settled by the RMS check of NOTES.md)
-------------------------------------------------
``S(Ω)`` is a **one-sided** spectral density in the angular spatial frequency Ω [rad/m], defined
for Ω > 0 only, such that the variance of the profile is

    σ² = ∫_{Ω1}^{Ω2} S(Ω) dΩ            (band Ω1 = 2π/λ_max … Ω2 = 2π/λ_min).

With the FRA formula ``S = k·Av·Ωc² / (Ω²(Ω² + Ωc²))`` [cm²/(rad/m)], class 6 over 1–50 m gives
σ = 2.30 mm, the value quoted for this spectrum, so this is the convention the formula is written
in. A random-phase series ``r(x) = Σ a_j cos(Ω_j x + φ_j)`` then needs ``a_j² / 2 = S(Ω_j) ΔΩ``,
i.e. ``a_j = sqrt(2 S ΔΩ)``; here ``S ΔΩ`` is replaced by the exact integral of S over the bin, so
the discrete variance equals the band integral exactly. :func:`welch_psd` returns an estimate in
the same convention (``∫ S dΩ`` = variance).

All public functions take and return SI: x and r in [m], Ω in [rad/m], S in [m²/(rad/m)]. The
profile height r is positive **up** (a bump raises the rail top), matching the z-up convention of
the mesh and of :mod:`warptrack.vehicle`.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# US FRA vertical profile spectrum. Source: Chen, Wu, Yao & Su, Lubricants 2025, 13(2), 58, Table 5
# (the FRA track-class spectra; class 6 is the best track and the one the paper uses).
FRA_K = 0.25
"""Dimensionless factor k of the FRA formula (Table 5)."""
FRA_OMEGA_C = 0.8245
"""Cut-off spatial frequency Ωc [rad/m] (Table 5, the same for every class)."""
FRA_AV_CM2_RAD_PER_M = {1: 1.2107, 2: 1.0181, 3: 0.6816, 4: 0.5376, 5: 0.2059, 6: 0.0339}
"""Roughness constant Av per FRA class [cm²·rad/m] (Table 5)."""
FRA_VALID_WAVELENGTH = (1.524, 304.8)
"""Wavelength range [m] over which the FRA fits were made (5 ft … 1000 ft)."""

CM2_TO_M2 = 1.0e-4
DEFAULT_BAND = (1.0, 50.0)
"""Default wavelength band [m] of generated profiles (λ_min, λ_max)."""


@dataclass(frozen=True, kw_only=True)
class FraPsd:
    """US FRA vertical profile spectrum of one track class.

    ``S(Ω) = k·Av·Ωc² / (Ω²(Ω² + Ωc²))``, one-sided in Ω > 0 (see the module docstring).
    """

    track_class: int = 6
    """FRA track class, 1 (worst) … 6 (best)."""

    def __post_init__(self):
        if self.track_class not in FRA_AV_CM2_RAD_PER_M:
            raise ValueError(
                f"FraPsd.track_class must be an integer in 1..6, got {self.track_class!r}"
            )

    @property
    def av(self) -> float:
        """Roughness constant Av [m²·rad/m]."""
        return FRA_AV_CM2_RAD_PER_M[self.track_class] * CM2_TO_M2

    def __call__(self, omega):
        """S(Ω) [m²/(rad/m)] at spatial frequencies Ω [rad/m] (> 0)."""
        omega = np.asarray(omega, dtype=float)
        if np.any(omega <= 0.0):
            raise ValueError("FraPsd: spatial frequencies must be > 0 [rad/m]")
        wc2 = FRA_OMEGA_C**2
        return FRA_K * self.av * wc2 / (omega**2 * (omega**2 + wc2))

    def primitive(self, omega):
        """An antiderivative of S, F(Ω) [m²], so that ∫_a^b S = F(b) − F(a).

        From the partial fractions ``Ωc²/(Ω²(Ω²+Ωc²)) = 1/Ω² − 1/(Ω²+Ωc²)``.
        """
        omega = np.asarray(omega, dtype=float)
        return FRA_K * self.av * (-1.0 / omega - np.arctan(omega / FRA_OMEGA_C) / FRA_OMEGA_C)

    def band_variance(self, band=DEFAULT_BAND) -> float:
        """∫ S dΩ [m²] over the wavelength band (λ_min, λ_max) [m]."""
        lo, hi = _band_to_omega(band)
        return float(self.primitive(hi) - self.primitive(lo))

    def band_rms(self, band=DEFAULT_BAND) -> float:
        """RMS profile height [m] over the wavelength band: sqrt(∫ S dΩ)."""
        return math.sqrt(self.band_variance(band))


def _band_to_omega(band):
    lam_min, lam_max = (float(b) for b in band)
    if not (0.0 < lam_min < lam_max):
        raise ValueError(f"wavelength band must satisfy 0 < λ_min < λ_max [m], got {band!r}")
    return 2.0 * math.pi / lam_max, 2.0 * math.pi / lam_min


class Profile:
    """A vertical rail-top profile r(x).

    ``x``: positions [m], shape [n], strictly increasing; ``r``: profile height [m], shape [n],
    positive up.
    """

    def __init__(self, x, r):
        x = np.asarray(x, dtype=float).ravel()
        r = np.asarray(r, dtype=float).ravel()
        if x.shape != r.shape:
            raise ValueError(f"Profile: x and r differ in length ({x.size} vs {r.size})")
        if x.size < 2:
            raise ValueError("Profile: needs at least 2 points")
        if not np.all(np.isfinite(x)) or not np.all(np.isfinite(r)):
            raise ValueError("Profile: x and r must be finite")
        if np.any(np.diff(x) <= 0.0):
            raise ValueError("Profile: x must be strictly increasing [m]")
        self.x = x
        self.r = r

    def __len__(self):
        return self.x.size

    @property
    def length(self) -> float:
        """Span x[-1] − x[0] [m]."""
        return float(self.x[-1] - self.x[0])

    def rms(self) -> float:
        """Root mean square of r over the samples [m] (sample mean square, no mean removal)."""
        return float(np.sqrt(np.mean(self.r**2)))

    def sample(self, x):
        """r at positions ``x`` [m] by linear interpolation; ValueError outside [x[0], x[-1]]."""
        x = np.asarray(x, dtype=float)
        tol = 1e-9 * max(1.0, abs(self.x[0]), abs(self.x[-1]))
        if np.any(x < self.x[0] - tol) or np.any(x > self.x[-1] + tol):
            raise ValueError(
                f"Profile.sample: positions outside the profile [{self.x[0]}, {self.x[-1]}] m"
            )
        return np.interp(x, self.x, self.r)

    def is_uniform(self, rtol=1e-9) -> bool:
        """Whether the x spacing is uniform (to ``rtol`` of the mean spacing)."""
        d = np.diff(self.x)
        return bool(np.all(np.abs(d - d.mean()) <= rtol * d.mean()))

    def uniform_table(self, dx=None):
        """The profile as a uniform table ``(x0 [m], dx [m], values [m])`` for the device kernels.

        The native grid is used when it is uniform and ``dx`` is None; otherwise r is resampled
        (linear interpolation) on ``x0 + i·dx`` up to the last point that fits.
        """
        if dx is None:
            if self.is_uniform():
                return float(self.x[0]), float(np.diff(self.x).mean()), self.r.copy()
            dx = float(np.diff(self.x).min())
        n = int(math.floor(self.length / dx + 1e-9)) + 1
        xs = self.x[0] + dx * np.arange(n)
        return float(self.x[0]), float(dx), np.interp(xs, self.x, self.r)

    # -- files -------------------------------------------------------------------------------
    def to_csv(self, path):
        """Write columns ``x [m]``, ``r [m]`` (header line, then one row per point)."""
        path = Path(path)
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["x [m]", "r [m]"])
            for xi, ri in zip(self.x, self.r):
                w.writerow([repr(float(xi)), repr(float(ri))])

    @classmethod
    def from_csv(cls, path):
        """Read a profile written by :meth:`to_csv` (columns ``x [m]`` and ``r [m]``, any order;
        other columns are ignored). Raises ValueError naming a missing or non-numeric column."""
        path = Path(path)
        with path.open(newline="") as fh:
            rows = list(csv.reader(fh))
        if not rows:
            raise ValueError(f"{path}: empty file; expected columns 'x [m]' and 'r [m]'")
        header = [h.strip() for h in rows[0]]
        cols = {}
        for name in ("x [m]", "r [m]"):
            if name not in header:
                raise ValueError(
                    f"{path}: missing column {name!r}; found {header!r} "
                    "(expected 'x [m]' and 'r [m]', SI units)"
                )
            cols[name] = header.index(name)
        data = {name: [] for name in cols}
        for lineno, row in enumerate(rows[1:], start=2):
            if not row or all(not c.strip() for c in row):
                continue
            for name, j in cols.items():
                try:
                    data[name].append(float(row[j]))
                except (IndexError, ValueError):
                    cell = row[j] if j < len(row) else "<missing>"
                    raise ValueError(
                        f"{path}:{lineno}: column {name!r} has a non-numeric value {cell!r}"
                    ) from None
        return cls(data["x [m]"], data["r [m]"])

    # -- constructors ------------------------------------------------------------------------
    @staticmethod
    def _grid(length, dx, x0):
        if length <= 0.0 or dx <= 0.0:
            raise ValueError(f"Profile: length and dx must be > 0 [m], got {length}, {dx}")
        n = int(round(length / dx))
        if n < 2:
            raise ValueError("Profile: length/dx gives fewer than 2 points")
        return x0 + dx * np.arange(n + 1)

    @classmethod
    def smooth(cls, *, length, dx=0.05, x0=0.0):
        """A perfectly smooth rail, r ≡ 0, on [x0, x0+length] [m]."""
        x = cls._grid(length, dx, x0)
        return cls(x, np.zeros_like(x))

    @classmethod
    def harmonic(cls, *, amplitude, wavelength, length, dx=0.05, x0=0.0, phase=0.0):
        """r = amplitude·cos(2π x/wavelength + phase) [m] on [x0, x0+length]."""
        if wavelength <= 0.0:
            raise ValueError(f"Profile.harmonic: wavelength must be > 0 [m], got {wavelength}")
        x = cls._grid(length, dx, x0)
        return cls(x, amplitude * np.cos(2.0 * math.pi * x / wavelength + phase))

    @classmethod
    def cosine_dip(cls, *, depth, dip_length, centre, length, dx=0.01, x0=0.0):
        """A single cosine dip: r = −depth·(1 + cos(2π(x − centre)/dip_length))/2 for
        |x − centre| < dip_length/2, else 0. ``depth`` > 0 lowers the rail (a dip, e.g. a dipped
        joint or a settlement); ``depth`` < 0 makes a bump. Smooth (C¹) at its ends."""
        if dip_length <= 0.0:
            raise ValueError(f"Profile.cosine_dip: dip_length must be > 0 [m], got {dip_length}")
        x = cls._grid(length, dx, x0)
        s = x - centre
        inside = np.abs(s) < 0.5 * dip_length
        r = np.where(inside, -0.5 * depth * (1.0 + np.cos(2.0 * math.pi * s / dip_length)), 0.0)
        return cls(x, r)

    @classmethod
    def random(cls, psd, *, length, dx=0.05, band=DEFAULT_BAND, seed=0, x0=0.0):
        """A seeded random-phase realisation of ``psd`` over the wavelength ``band`` [m].

        The grid is ``x0 + i·dx``, i = 0 … N−1 with N = round(length/dx); the series uses the
        harmonics Ω_j = j·2π/(N·dx) of the profile period, each standing for the frequency bin
        [Ω_j − ΔΩ/2, Ω_j + ΔΩ/2] clipped to the band, with amplitude a_j = sqrt(2 ∫_bin S dΩ) and
        a uniform random phase. The bins tile the band, so the profile's mean square over one
        period equals ∫_band S dΩ exactly (discrete orthogonality of the harmonics). Summed with
        an inverse real FFT. The same ``seed`` always gives the same profile.
        """
        n = int(round(length / dx))
        if n < 4:
            raise ValueError("Profile.random: length/dx gives fewer than 4 points")
        period = n * dx
        lo, hi = _band_to_omega(band)
        if period < 2.0 * math.pi / lo * (1.0 - 1e-12):
            raise ValueError(
                f"Profile.random: length {period} m is shorter than the longest wavelength "
                f"{band[1]} m of the band"
            )
        d_omega = 2.0 * math.pi / period
        j_lo = int(math.floor(lo / d_omega + 0.5))
        j_hi = int(math.floor(hi / d_omega + 0.5))
        if j_hi >= n // 2:
            raise ValueError(
                f"Profile.random: dx = {dx} m cannot resolve the shortest wavelength {band[0]} m "
                "(need dx < λ_min/2; ~λ_min/10 for accurate linear interpolation)"
            )
        j = np.arange(max(j_lo, 1), j_hi + 1)
        omega = j * d_omega
        edge_lo = np.maximum(omega - 0.5 * d_omega, lo)
        edge_hi = np.minimum(omega + 0.5 * d_omega, hi)
        keep = edge_hi > edge_lo
        j, omega, edge_lo, edge_hi = j[keep], omega[keep], edge_lo[keep], edge_hi[keep]
        amp = np.sqrt(2.0 * (psd.primitive(edge_hi) - psd.primitive(edge_lo)))
        rng = np.random.default_rng(seed)
        phase = rng.uniform(0.0, 2.0 * math.pi, size=j.size)
        # r_i = Σ a_j cos(Ω_j (x0 + i dx) + φ_j) = Σ a_j cos(2π j i / N + φ'_j)
        coeff = np.zeros(n // 2 + 1, dtype=complex)
        coeff[j] = 0.5 * n * amp * np.exp(1j * (phase + omega * x0))
        r = np.fft.irfft(coeff, n=n)
        return cls(x0 + dx * np.arange(n), r)


def welch_psd(profile, *, segment_length=None, overlap=0.5, window="hann"):
    """Welch estimate of the one-sided PSD of a uniformly sampled profile.

    Returns ``(omega [rad/m], S [m²/(rad/m)])`` without the Ω = 0 bin, in the module's
    convention (∫ S dΩ = variance). ``segment_length`` [m] defaults to ~1/8 of the profile
    (a power of two of samples, at least 256); ``overlap`` is the fraction of a segment shared by
    neighbours. Converted from scipy's density in cycles/m by ``S_Ω = S_f / (2π)``, ``Ω = 2πf``.
    """
    from scipy.signal import welch

    if not profile.is_uniform(rtol=1e-6):
        raise ValueError("welch_psd: the profile must be uniformly sampled")
    dx = float(np.diff(profile.x).mean())
    n = len(profile)
    if segment_length is None:
        nperseg = max(256, 2 ** int(math.floor(math.log2(max(n // 8, 1)))))
    else:
        nperseg = int(round(segment_length / dx))
    nperseg = min(nperseg, n)
    f, s_f = welch(
        profile.r,
        fs=1.0 / dx,
        window=window,
        nperseg=nperseg,
        noverlap=int(round(overlap * nperseg)),
        detrend=False,
        scaling="density",
        return_onesided=True,
    )
    return 2.0 * math.pi * f[1:], s_f[1:] / (2.0 * math.pi)
