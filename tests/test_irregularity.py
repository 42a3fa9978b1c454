"""Verification of the FRA irregularity spectrum, the random profiles and the profile helpers.

The reference spectrum is written out here independently of the module, from Table 5 of the paper
(S = k·Av·Ωc²/(Ω²(Ω²+Ωc²)) cm²/(rad/m), k = 0.25, Ωc = 0.8245 rad/m) and integrated with
scipy's adaptive quadrature.
"""

import math

import numpy as np
import pytest
from scipy import integrate, signal, stats

from warptrack.irregularity import FraPsd, Profile, welch_psd

AV_TABLE5 = {1: 1.2107, 2: 1.0181, 3: 0.6816, 4: 0.5376, 5: 0.2059, 6: 0.0339}  # cm²·rad/m


def s_reference(omega, track_class):
    """FRA vertical PSD [m²/(rad/m)], Table 5 formula in cm² converted to m²."""
    wc = 0.8245
    return 0.25 * AV_TABLE5[track_class] * wc**2 / (omega**2 * (omega**2 + wc**2)) * 1e-4


def band_rms_reference(track_class, lam_min, lam_max):
    """sqrt(∫ S dΩ) [m] over the wavelength band, by adaptive quadrature."""
    val, _ = integrate.quad(s_reference, 2 * math.pi / lam_max, 2 * math.pi / lam_min,
                            args=(track_class,), epsabs=0.0, epsrel=1e-12, limit=200)
    return math.sqrt(val)


RMS_RTOL = 0.03
"""Brief's bound for RMS = sqrt(∫S dΩ). A factor-2 convention error (one- vs two-sided, or a_k =
sqrt(S ΔΩ)) moves the RMS by 41 %, a 2π error by a factor 2.5, so 3 % separates them cleanly."""


def test_psd_matches_table5_formula():
    """The module's S(Ω) in SI equals the Table 5 formula converted from cm² (a unit check).
    Tolerance: float64 round-off."""
    omega = np.geomspace(0.05, 10.0, 50)
    for c in range(1, 7):
        np.testing.assert_allclose(FraPsd(track_class=c)(omega), s_reference(omega, c), rtol=1e-12)


def test_class6_band_rms_is_notes_value():
    """Class 6 over 1–50 m: sqrt(∫S dΩ) ≈ 2.3 mm (NOTES.md). The closed-form band integral must
    equal quadrature to 1e-9; the NOTES figure is quoted to 2 digits, so ±0.05 mm."""
    rms = FraPsd(track_class=6).band_rms((1.0, 50.0))
    assert rms == pytest.approx(band_rms_reference(6, 1.0, 50.0), rel=1e-9)
    assert rms == pytest.approx(2.3e-3, abs=0.05e-3)


@pytest.mark.parametrize("track_class,band,length,dx,seed,x0", [
    (6, (1.0, 50.0), 200.0, 0.05, 0, 0.0),
    (6, (1.0, 50.0), 106.0, 0.05, 7, -3.2),
    (4, (1.0, 50.0), 500.0, 0.1, 3, 10.0),
    (1, (2.0, 30.0), 120.0, 0.1, 11, 0.0),
])
def test_generated_rms_equals_band_integral(track_class, band, length, dx, seed, x0):
    """RMS of a generated profile = sqrt(∫_band S dΩ) (reference by quadrature) within RMS_RTOL.
    The profile is one period of its harmonic series, so the sample RMS has no random part."""
    p = Profile.random(FraPsd(track_class=track_class), length=length, dx=dx, band=band,
                       seed=seed, x0=x0)
    assert len(p) == round(length / dx)
    ref = band_rms_reference(track_class, *band)
    assert p.rms() == pytest.approx(ref, rel=RMS_RTOL)
    assert abs(p.r.mean()) < 1e-12  # no DC component below the band


def _welch_dof(nperseg, step, n_segments):
    """Equivalent χ² degrees of freedom of a Hann-window Welch average (Welch 1967, eq. for
    overlapped segments): ν = 2K / (1 + 2 Σ_j (1 − j/K) ρ_j²), ρ_j the window overlap
    correlation at a shift of j·step samples."""
    w = signal.get_window("hann", nperseg)
    norm = np.sum(w**2)
    s = 0.0
    for j in range(1, n_segments):
        shift = j * step
        if shift >= nperseg:
            break
        rho = np.sum(w[: nperseg - shift] * w[shift:]) / norm
        s += (1.0 - j / n_segments) * rho**2
    return 2.0 * n_segments / (1.0 + 2.0 * s)


def test_welch_psd_follows_spectrum():
    """A 4 km class-6 profile's Welch estimate (102.4 m Hann segments, 50 % overlap) follows S.

    Statistics: for a Gaussian process each Welch bin is S·χ²_ν/ν with ν from `_welch_dof`
    (~146 here, relative s.d. sqrt(2/ν) ≈ 12 %); a random-phase series with fixed amplitudes
    scatters less, so the Gaussian bounds are conservative.
    - every tested bin lies inside the two-sided χ²_ν interval of probability 1 − 1e-4 per bin
      (Bonferroni over ~77 bins: a correct generator fails with < 1 % chance for a new seed);
    - the mean ratio Ŝ/S over the bins lies within 1 ± 0.08: its s.d. is ≤ 0.12/sqrt(~40
      independent bins, neighbours of a Hann estimate being correlated) ≈ 0.02, and 0.08 also
      covers the ≤ 3 % smoothing bias of the Hann window on S ∝ Ω^-4 at Ω ≥ 12 bins.
    Bins: Ω in [0.75, 5.5] rad/m, >= 12 resolution bins from the band's edges (leakage and the
    spectral window's bias there). A factor-2 or 2π convention error fails the mean test."""
    dx, length, seg = 0.1, 4000.0, 102.4
    psd = FraPsd(track_class=6)
    p = Profile.random(psd, length=length, dx=dx, band=(1.0, 50.0), seed=2024)
    omega, s_hat = welch_psd(p, segment_length=seg, overlap=0.5)
    nperseg = int(round(seg / dx))
    step = nperseg // 2
    k = (len(p) - nperseg) // step + 1
    nu = _welch_dof(nperseg, step, k)
    sel = (omega >= 0.75) & (omega <= 5.5)
    ratio = s_hat[sel] / s_reference(omega[sel], 6)
    lo, hi = stats.chi2.ppf([0.5e-4, 1 - 0.5e-4], nu) / nu
    assert sel.sum() > 50
    assert np.all((ratio > lo) & (ratio < hi)), (ratio.min(), ratio.max(), lo, hi)
    assert ratio.mean() == pytest.approx(1.0, abs=0.08)


def test_welch_psd_integrates_to_variance():
    """Convention of `welch_psd`: ∫ Ŝ dΩ = variance for a single harmonic a·cos(Ωx), whose
    variance is a²/2. The density scaling of a Hann Welch estimate keeps the mean square of each
    segment; leakage only moves power between bins, and the sidelobe power lost beyond Nyquist
    or at Ω = 0 is far below 1e-4 for a line 10+ bins from both. Tolerance 1 %; a missed 2π
    (a factor 6.3) or a two-sided scaling (a factor 2) fails. Wavelength 1.7 m: not a whole
    number of periods per segment, so leakage is present."""
    a, lam = 2.0e-3, 1.7
    p = Profile.harmonic(amplitude=a, wavelength=lam, length=2047 * 0.05, dx=0.05)
    omega, s_hat = welch_psd(p, segment_length=256 * 0.05)
    d_omega = omega[1] - omega[0]
    assert np.sum(s_hat) * d_omega == pytest.approx(0.5 * a**2, rel=0.01)
    assert omega[np.argmax(s_hat)] == pytest.approx(2 * math.pi / lam, abs=d_omega)


def test_same_seed_same_profile():
    """Seeded generation repeats exactly; another seed gives another profile."""
    psd = FraPsd(track_class=6)
    a = Profile.random(psd, length=150.0, dx=0.05, seed=42)
    b = Profile.random(psd, length=150.0, dx=0.05, seed=42)
    c = Profile.random(psd, length=150.0, dx=0.05, seed=43)
    np.testing.assert_array_equal(a.r, b.r)
    np.testing.assert_array_equal(a.x, b.x)
    assert np.max(np.abs(a.r - c.r)) > 0.1 * a.rms()


def test_class_ordering():
    """Class 1 (worst) to 6 (best): S strictly decreasing at every Ω, and so is the band RMS
    (Table 5 Av decreases with class, Ωc shared)."""
    omega = np.geomspace(0.1, 7.0, 30)
    s = np.array([FraPsd(track_class=c)(omega) for c in range(1, 7)])
    assert np.all(np.diff(s, axis=0) < 0.0)
    rms = [FraPsd(track_class=c).band_rms() for c in range(1, 7)]
    assert all(r1 > r2 for r1, r2 in zip(rms, rms[1:]))
    with pytest.raises(ValueError, match="track_class"):
        FraPsd(track_class=7)


def test_csv_round_trip(tmp_path):
    """to_csv → from_csv reproduces x and r exactly (repr keeps all float64 digits)."""
    p = Profile.random(FraPsd(track_class=5), length=60.0, dx=0.05, seed=1, x0=-5.0)
    path = tmp_path / "profile.csv"
    p.to_csv(path)
    q = Profile.from_csv(path)
    np.testing.assert_array_equal(q.x, p.x)
    np.testing.assert_array_equal(q.r, p.r)


def test_csv_errors_name_the_column(tmp_path):
    """A missing or non-numeric column is reported by its name."""
    bad = tmp_path / "bad.csv"
    bad.write_text("x [m],z [m]\n0,0\n1,0\n")
    with pytest.raises(ValueError, match=r"r \[m\]"):
        Profile.from_csv(bad)
    bad.write_text("x [mm],r [m]\n0,0\n1,0\n")
    with pytest.raises(ValueError, match=r"x \[m\]"):
        Profile.from_csv(bad)
    bad.write_text("r [m],x [m]\n0,0\nabc,1\n")
    with pytest.raises(ValueError, match=r"r \[m\].*abc"):
        Profile.from_csv(bad)
    bad.write_text("x [m],r [m]\n0,0\n0,1\n")
    with pytest.raises(ValueError, match="increasing"):
        Profile.from_csv(bad)


def test_sample_linear_interpolation_error_bound():
    """`sample` between grid points of a harmonic stays within the linear-interpolation bound
    |e| <= dx²/8·max|r''| = dx²·a·Ω²/8 (Ω = 2π/λ) of the exact cosine, and is exact at nodes;
    positions off the profile raise."""
    a, lam, dx = 1.0e-3, 1.5, 0.05
    p = Profile.harmonic(amplitude=a, wavelength=lam, length=30.0, dx=dx, phase=0.3)
    rng = np.random.default_rng(0)
    xs = rng.uniform(0.0, 30.0, 2000)
    exact = a * np.cos(2 * math.pi * xs / lam + 0.3)
    bound = dx**2 * a * (2 * math.pi / lam) ** 2 / 8
    assert np.max(np.abs(p.sample(xs) - exact)) <= bound * (1 + 1e-9)
    np.testing.assert_allclose(p.sample(p.x[::7]), p.r[::7], rtol=0, atol=1e-18)
    with pytest.raises(ValueError, match="outside"):
        p.sample([30.5])


def test_cosine_dip_shape():
    """Cosine dip: −depth at its centre, 0 beyond ±dip_length/2, continuous slope (|Δr| between
    neighbours bounded by max slope·dx = depth·π/dip_length·dx)."""
    depth, L, c, dx = 2.0e-3, 1.0, 10.0, 0.01
    p = Profile.cosine_dip(depth=depth, dip_length=L, centre=c, length=20.0, dx=dx)
    assert p.sample(c) == pytest.approx(-depth, rel=1e-12)
    assert np.all(p.r[np.abs(p.x - c) >= 0.5 * L] == 0.0)
    assert np.all(p.r <= 0.0)
    assert np.max(np.abs(np.diff(p.r))) <= depth * math.pi / L * dx * (1 + 1e-9)
    bump = Profile.cosine_dip(depth=-depth, dip_length=L, centre=c, length=20.0, dx=dx)
    np.testing.assert_allclose(bump.r, -p.r)


def test_uniform_table_resamples_nonuniform():
    """A non-uniform profile becomes a uniform table; on a linear r(x) linear interpolation is
    exact, so the table values equal the line (round-off)."""
    x = np.array([0.0, 0.3, 1.0, 1.1, 2.5, 4.0])
    p = Profile(x, 0.002 * x - 0.001)
    x0, dx, vals = p.uniform_table(dx=0.25)
    xs = x0 + dx * np.arange(vals.size)
    assert x0 == 0.0 and dx == 0.25 and xs[-1] == 4.0
    np.testing.assert_allclose(vals, 0.002 * xs - 0.001, atol=1e-15)
