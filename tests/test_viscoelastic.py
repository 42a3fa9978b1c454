"""CA-mortar viscoelastic models (host side, CPU, seconds).

References: Chen, Wu, Yao & Su, Lubricants 2025, 13(2), 58, Tables 2 and 3 (the built-in data);
Mittag-Leffler identities from Gorenflo, Kilbas, Mainardi & Rogosin, *Mittag-Leffler Functions*
(2014), ch. 3; /work/shared/reference/NOTES.md for the Table 3 vs Table 2 agreement.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate, linalg, special

from warptrack import viscoelastic as ve
from warptrack.cli import main

TEMPERATURES_C = (-20.0, 0.0, 20.0, 40.0)

ML_RTOL = 1.0e-11
"""Mittag-Leffler against closed forms: the integral branch asks quad for 1e-13 per sub-interval and
the series stops at terms < 1e-17; two decades are left for rounding in the integrand."""

PRONY_EXACT_RTOL = 1.0e-12
"""Exact Prony creep vs a closed form: brentq converges to 4 eps in each root, and J is a short sum
of positive terms (condition ~1), so agreement to ~1e-14 is expected; 1e-12 leaves margin."""

EXPM_RTOL = 1.0e-9
"""Exact Prony creep vs the matrix exponential of the internal-variable ODE: expm's backward
error is ~eps * ||M t||, with ||M t|| up to ~1e6 (t/tau_min at 1e4 s), so ~1e-10; 1e-9 margin."""

VOLTERRA_RTOL = 1.0e-9
"""Residual of int_0^t G(t - s) dJ(s) = 1: smooth integrands, quad asked for 1e-12."""

CONVERSION_CREEP_TOL = 0.01
"""Converted Prony vs FM creep over 1-3000 s: the design target of the FM -> Prony conversion. 1 %
is well inside the scatter of the measured curves about the FM fits (R^2 0.957-0.995, Table 2) and
about three times the 0.3 % the paper's own Table 3 series achieves (NOTES.md)."""

CREEP_WINDOW_S = (1.0, 3000.0)

TABLE3_CLAIM = 0.003
"""NOTES.md: Table 3's series reproduces Table 2's FM creep curves within 0.3 % from 1 s to ~1000 s."""

FIT_SIGMAS = 4.0
"""A fitted parameter may sit this many standard errors from the truth (two-sided Gaussian
coverage 99.994 %): a seeded test that should not fail by chance."""

FIT_INFORMATIVE = 0.10
"""Relative standard error below which the synthetic creep test pins a parameter; without it the
FIT_SIGMAS check could pass with useless estimates."""


def _creep_times(n: int = 300) -> np.ndarray:
    return np.logspace(math.log10(CREEP_WINDOW_S[0]), math.log10(CREEP_WINDOW_S[1]), n)


# --- Mittag-Leffler ---------------------------------------------------------------------------


def test_mittag_leffler_alpha_half_is_erfcx():
    # E_{1/2}(-x) = exp(x^2) erfc(x); x spans the series (x <= 1) and the integral branch
    x = np.logspace(-3, 3, 61)
    np.testing.assert_allclose(ve.mittag_leffler(0.5, -x), special.erfcx(x), rtol=ML_RTOL, atol=0)


def test_mittag_leffler_alpha_one_is_exp():
    x = np.linspace(0.0, 30.0, 31)
    np.testing.assert_allclose(ve.mittag_leffler(1.0, -x), np.exp(-x), rtol=ML_RTOL, atol=0)
    # the integral branch as alpha -> 1: E_alpha(-x) is smooth in alpha, slope O(1) at x = 2
    np.testing.assert_allclose(ve._ml_integral(1 - 1e-9, 2.0), math.exp(-2.0), rtol=1e-7)


@pytest.mark.parametrize("alpha", [0.19, 0.253, 0.32, 0.75])
def test_mittag_leffler_series_and_integral_agree(alpha):
    # both representations are valid for all x; they are used on either side of x = 1
    for x in (0.3, 0.6, 1.0, 1.5):
        assert ve._ml_integral(alpha, x) == pytest.approx(ve._ml_series(alpha, x), rel=ML_RTOL)


@pytest.mark.parametrize("alpha", [0.19, 0.32, 0.75])
def test_mittag_leffler_large_argument_asymptotic(alpha):
    # E_alpha(-x) ~ sum_{k=1}^{K} (-1)^(k+1) x^-k / Gamma(1 - alpha k), error below the next term
    for x in (1e3, 1e4, 1e5):
        terms = [(-1) ** (k + 1) * x**-k * special.rgamma(1 - alpha * k) for k in range(1, 5)]
        value = sum(terms[:3])
        tol = 10 * abs(terms[3] / value) + ML_RTOL
        assert ve.mittag_leffler(alpha, -x) == pytest.approx(value, rel=tol)


# --- fractional Maxwell -------------------------------------------------------------------------


def test_fm_relaxation_and_creep_are_inverse():
    # Volterra identity: int_0^t G(t - s) J'(s) ds + G(t) J(0) = 1, with J'(s) = s^(a-1)/(eta Gamma(a));
    # the s^(a-1) singularity is handled by quad's algebraic weight.
    fm = ve.ca_mortar_fm(20.0)
    a = fm.alpha
    for t in (1.0, 100.0, 1e4):
        conv = integrate.quad(
            lambda s: float(fm.relaxation_modulus(t - s)), 0.0, t, weight="alg", wvar=(a - 1.0, 0.0),
            epsabs=0, epsrel=1e-12, limit=200,
        )[0] / (fm.viscosity * special.gamma(a))
        assert conv + float(fm.relaxation_modulus(t)) / fm.youngs_modulus == pytest.approx(1.0, rel=VOLTERRA_RTOL)


def test_fm_laplace_modulus_is_transform_of_relaxation():
    # E*(s)/s = int_0^inf G(t) exp(-s t) dt, checked at s = 1/tau; tail beyond 60 tau is < e^-60
    fm = ve.ca_mortar_fm(0.0)
    tau = fm.relaxation_time
    s = 1.0 / tau
    numeric = sum(
        integrate.quad(lambda t: float(fm.relaxation_modulus(t)) * math.exp(-s * t), a, b,
                       epsabs=0, epsrel=1e-12, limit=200)[0]
        for a, b in ((0.0, 1e-6 * tau), (1e-6 * tau, 1e-2 * tau), (1e-2 * tau, tau), (tau, 60 * tau))
    )
    assert numeric == pytest.approx(float(fm.laplace_modulus(s).real) / s, rel=VOLTERRA_RTOL)
    # limits of the dynamic modulus: E at high frequency, zero at low; loss modulus positive. With
    # x = (i omega tau)^alpha, |E*|/E = |x/(1+x)|: 1 - O(1/|x|) = 1 - 0.3 % at omega tau = 1e8 and
    # O(|x|) = 0.3 % at 1e-8 (alpha = 0.32), both inside the 1 % bounds below.
    omega = np.logspace(-8, 8, 17) / tau
    e_dyn = fm.complex_modulus(omega)
    assert np.all(e_dyn.imag > 0) and abs(e_dyn[-1]) == pytest.approx(fm.youngs_modulus, rel=1e-2)
    assert abs(e_dyn[0]) < 1e-2 * fm.youngs_modulus


# --- exact Prony creep -------------------------------------------------------------------------


def test_prony_creep_one_term_closed_form():
    # a Zener solid is a one-term Prony series; its creep compliance is known in closed form
    zener = ve.ca_mortar_zener(20.0)
    t = np.logspace(-2, 5, 50)
    np.testing.assert_allclose(zener.as_prony().creep_compliance(t), zener.creep_compliance(t),
                               rtol=PRONY_EXACT_RTOL, atol=0)


@pytest.mark.parametrize("temperature_C", TEMPERATURES_C)
def test_prony_creep_matches_internal_variable_ode(temperature_C):
    # Under unit stress, Maxwell-branch stresses q obey dq/dt = M q, M = a (1/tau)^T / E0 - diag(1/tau),
    # q(0) = a/E0, and strain = (1 - sum q)/E_inf: solved here by the matrix exponential, with no
    # partial fractions or root finding.
    prony = ve.ca_mortar_prony(temperature_C, "table3")
    a = prony.youngs_modulus * np.array(prony.g)
    inv_tau = 1.0 / np.array(prony.tau)
    m = np.outer(a, inv_tau) / prony.youngs_modulus - np.diag(inv_tau)
    t = np.logspace(-3, 4, 29)
    strain = [(1.0 - np.sum(linalg.expm(m * ti) @ (a / prony.youngs_modulus))) / prony.equilibrium_modulus for ti in t]
    np.testing.assert_allclose(prony.creep_compliance(t), strain, rtol=EXPM_RTOL, atol=0)


def test_prony_creep_solves_volterra_and_interlaces():
    prony = ve.ca_mortar_prony(20.0)
    spec = prony.retardation()
    assert spec.instantaneous_compliance == pytest.approx(1.0 / prony.youngs_modulus, rel=PRONY_EXACT_RTOL)
    assert spec.long_term_compliance == pytest.approx(1.0 / prony.equilibrium_modulus, rel=PRONY_EXACT_RTOL)
    assert all(c > 0 for c in spec.c)
    taus, thetas = sorted(prony.tau), sorted(spec.theta)
    assert all(taus[k] < thetas[k] for k in range(len(taus)))
    assert all(thetas[k] < taus[k + 1] for k in range(len(taus) - 1))
    # int_0^t G(u) J'(t - u) du + G(t) J0 = 1 with J'(s) = sum c_k/theta_k exp(-s/theta_k), by quad
    # on panels graded towards u = 0 (G varies on the scale tau_min) and u = t (J' on theta_min)
    def j_rate(s):
        return sum(c / th * math.exp(-s / th) for c, th in zip(spec.c, spec.theta))

    for t in (0.5, 30.0, 3000.0):
        grade = np.logspace(-4, math.log10(t), 40)[:-1]
        edges = np.unique(np.r_[0.0, grade, t - grade, t])
        conv = sum(
            integrate.quad(lambda u: float(prony.relaxation_modulus(u)) * j_rate(t - u), a, b,
                           epsabs=0, epsrel=1e-12, limit=200)[0]
            for a, b in zip(edges[:-1], edges[1:])
        )
        total = conv + float(prony.relaxation_modulus(t)) * spec.instantaneous_compliance
        assert total == pytest.approx(1.0, rel=VOLTERRA_RTOL)


def test_prony_validation_and_zero_terms():
    with pytest.raises(ValueError, match="sum g < 1"):
        ve.PronySeries(youngs_modulus=1e7, g=(0.6, 0.5), tau=(1.0, 10.0))
    with pytest.raises(ValueError, match="tau"):
        ve.PronySeries(youngs_modulus=1e7, g=(0.1,), tau=(0.0,))
    # a zero g_i drops out: same creep as without that term
    with_zero = ve.PronySeries(youngs_modulus=1e7, g=(0.3, 0.0, 0.2), tau=(1.0, 10.0, 100.0))
    without = ve.PronySeries(youngs_modulus=1e7, g=(0.3, 0.2), tau=(1.0, 100.0))
    t = np.logspace(-1, 4, 20)
    np.testing.assert_allclose(with_zero.creep_compliance(t), without.creep_compliance(t), rtol=PRONY_EXACT_RTOL)


# --- FM -> Prony conversion and Table 3 -------------------------------------------------------------


def test_converted_prony_reproduces_fm_creep():
    t = _creep_times()
    header = "".join(f"{tau:>9.0e}" for tau in ve.DEFAULT_PRONY_TAU)
    print(f"\n  T [C]  tau [s]:{header}   E0 [MPa]  max creep err")
    for temperature_C in TEMPERATURES_C:
        fm = ve.ca_mortar_fm(temperature_C)
        ours = ve.ca_mortar_prony(temperature_C)
        paper = ve.ca_mortar_prony(temperature_C, "table3")
        err_ours = ve.max_relative_creep_error(ours, fm, t)
        err_paper = ve.max_relative_creep_error(paper, fm, t)
        print(f"  {temperature_C:5.0f}  ours    " + "".join(f"{g:9.4f}" for g in ours.g)
              + f"   {ours.youngs_modulus / ve.MPA:8.3f}  {100 * err_ours:.3f} %")
        print(f"  {'':5}  Table 3 " + "".join(f"{g:9.4f}" for g in paper.g)
              + f"   {paper.youngs_modulus / ve.MPA:8.3f}  {100 * err_paper:.3f} %")
        assert err_ours < CONVERSION_CREEP_TOL, temperature_C
        assert all(g >= 0 for g in ours.g) and sum(ours.g) < 1
    # How far our g_i are from Table 3's, and why: a Prony series at fixed tau is not unique (nearly
    # collinear exponentials; many g give the same creep curve to < 0.5 %). The interior terms
    # (tau = 0.1..1000 s) agree within ~0.01; the end terms differ most, up to ~0.04 at tau = 1e-2 s
    # and ~0.055 at 1e4 s. The end terms absorb relaxation outside the window: Table 3 keeps
    # G0 ~ E and lumps relaxation faster than 10 ms into g(1e-2), our fit starts at G_FM(~ms); and
    # our larger g(1e4) follows the FM curve past 1000 s (0.1 % at 1e4 s vs Table 3's 1-4 %).


def _g_rounding_bound(prony: ve.PronySeries) -> float:
    """Relative change of J_inf = 1/(E0 (1 - sum g)) from rounding each printed g and G0 to four
    significant digits (half a unit of the last digit each) [-]."""
    half_ulp = [0.5 * 10.0 ** (math.floor(math.log10(g)) - 3) for g in prony.g]
    g0 = prony.youngs_modulus / ve.MPA
    return sum(half_ulp) / (1.0 - sum(prony.g)) + 0.5 * 10.0 ** (math.floor(math.log10(g0)) - 4) / g0


@pytest.mark.parametrize("temperature_C", TEMPERATURES_C)
def test_table3_prony_reproduces_table2_fm(temperature_C):
    # cross-check of the exact Prony creep routine on the paper's own pair of tables. Tolerance: the
    # 0.3 % of NOTES.md plus what rounding of the printed coefficients can move J by. Measured: 0.35 %
    # at -20 C (near 250 s), 0.28 / 0.30 / 0.13 % at 0 / 20 / 40 C: NOTES' 0.3 % is itself rounded.
    fm = ve.ca_mortar_fm(temperature_C)
    paper = ve.ca_mortar_prony(temperature_C, "table3")
    t = np.logspace(0, 3, 300)
    assert ve.max_relative_creep_error(paper, fm, t) < TABLE3_CLAIM + _g_rounding_bound(paper)


# --- fits -----------------------------------------------------------------------------------------


def test_fm_fit_recovers_parameters_from_noisy_data():
    truth = ve.ca_mortar_fm(20.0)
    t = np.linspace(1.0, 3000.0, 300)
    rng = np.random.default_rng(20250213)
    j_clean = truth.creep_compliance(t)
    j = j_clean + rng.normal(0.0, 0.005 * np.mean(j_clean), t.size)  # 0.5 % noise
    fit = ve.fit_fractional_maxwell(t, j)
    for name in ("youngs_modulus", "viscosity", "alpha"):
        true, got, sig = getattr(truth, name), getattr(fit.model, name), fit.stderr[name]
        assert sig < FIT_INFORMATIVE * true, name
        assert abs(got - true) < FIT_SIGMAS * sig, name


def test_zener_fit_recovers_parameters_from_noisy_data():
    truth = ve.ca_mortar_zener(0.0)
    t = np.linspace(1.0, 3000.0, 300)
    rng = np.random.default_rng(58)
    j_clean = truth.creep_compliance(t)
    fit = ve.fit_zener(t, j_clean + rng.normal(0.0, 0.005 * np.mean(j_clean), t.size))
    for name in ("youngs_modulus", "delayed_modulus", "viscosity"):
        true, got, sig = getattr(truth, name), getattr(fit.model, name), fit.stderr[name]
        assert sig < FIT_INFORMATIVE * true, name
        assert abs(got - true) < FIT_SIGMAS * sig, name


def test_fm_fits_fm_curves_better_than_zener():
    # the paper's finding (Table 2): with three parameters each, FM describes the CA-mortar creep
    # curves better than Zener. On the FM curves themselves FM is exact (R^2 = 1 to fit precision).
    t = np.linspace(1.0, 3000.0, 300)
    for temperature_C in TEMPERATURES_C:
        j = ve.ca_mortar_fm(temperature_C).creep_compliance(t)
        r2_fm = ve.fit_fractional_maxwell(t, j).r_squared
        r2_zener = ve.fit_zener(t, j).r_squared
        print(f"  {temperature_C:5.0f} C: R2 FM {r2_fm:.6f}  Zener {r2_zener:.4f}")
        assert r2_fm > r2_zener
        assert r2_fm > 1.0 - 1e-9  # a 3-parameter model fitted to its own noiseless curve


def test_fit_bounds_are_respected():
    t = np.linspace(1.0, 3000.0, 100)
    j = ve.ca_mortar_fm(20.0).creep_compliance(t)
    fit = ve.fit_fractional_maxwell(t, j, bounds={"alpha": (0.3, 0.9)})
    assert 0.3 <= fit.model.alpha <= 0.9 and fit.model.alpha == pytest.approx(0.3)


# --- temperature ----------------------------------------------------------------------------------


def test_builtin_table_matches_reference_file():
    # the package carries its own copy of Tables 2 and 3; compare it with the shared transcription
    ref_path = Path(__file__).resolve().parents[2] / "shared" / "reference" / "chen2025_tables.toml"
    if not ref_path.exists():
        pytest.skip("shared reference tables not present")
    import tomllib

    ref = tomllib.loads(ref_path.read_text())
    t2, t3 = ref["table2_creep_fits"], ref["table3_prony"]
    tab = ve.load_ca_mortar_table()
    assert tab.temperatures_C == tuple(t2["temperatures_C"])
    for k, temperature_C in enumerate(tab.temperatures_C):
        fm, z, p = ve.ca_mortar_fm(temperature_C), ve.ca_mortar_zener(temperature_C), tab.prony[k]
        assert fm.youngs_modulus == pytest.approx(t2["fm_E_MPa"][k] * 1e6, rel=1e-14)
        assert fm.viscosity == pytest.approx(t2["fm_eta_MPa_s_alpha"][k] * 1e6, rel=1e-14)
        assert fm.alpha == pytest.approx(t2["fm_alpha"][k], rel=1e-14)
        assert (z.youngs_modulus, z.delayed_modulus, z.viscosity) == pytest.approx(
            (t2["zener_E1_MPa"][k] * 1e6, t2["zener_E2_MPa"][k] * 1e6, t2["zener_lambda_MPa_s"][k] * 1e6), rel=1e-14)
        assert p.youngs_modulus == pytest.approx(t3["G0_MPa"][k] * 1e6, rel=1e-14)
        assert p.g == tuple(t3["g"][k]) and p.tau == tuple(t3["tau_s"])


def test_temperature_interpolation():
    tab = ve.load_ca_mortar_table()
    # at the nodes: the table values exactly
    for k, temperature_C in enumerate(tab.temperatures_C):
        assert ve.ca_mortar_fm(temperature_C) == tab.fm[k]
    # between nodes: log E, log eta and alpha linear in T (10 C is the midpoint of 0 and 20 C)
    mid, lo, hi = ve.ca_mortar_fm(10.0), tab.fm[1], tab.fm[2]
    assert mid.youngs_modulus == pytest.approx(math.sqrt(lo.youngs_modulus * hi.youngs_modulus), rel=1e-13)
    assert mid.viscosity == pytest.approx(math.sqrt(lo.viscosity * hi.viscosity), rel=1e-13)
    assert mid.alpha == pytest.approx(0.5 * (lo.alpha + hi.alpha), rel=1e-13)
    # so the interpolated creep curve lies between its neighbours at every time
    t = _creep_times(50)
    j_lo, j_mid, j_hi = lo.creep_compliance(t), mid.creep_compliance(t), hi.creep_compliance(t)
    assert np.all((j_mid - j_lo) * (j_mid - j_hi) <= 0)
    for bad in (-20.5, 40.01, 100.0):
        with pytest.raises(ValueError, match=r"temperature_C.*\[-20, 40\]"):
            ve.ca_mortar_prony(bad)


def test_user_table_extends_range():
    fm = (ve.FractionalMaxwell(youngs_modulus=50e6, viscosity=300e6, alpha=0.25),
          ve.FractionalMaxwell(youngs_modulus=8e6, viscosity=120e6, alpha=0.18))
    table = ve.CAMortarTable((-40.0, 60.0), fm)
    prony = ve.ca_mortar_prony(55.0, table=table)
    assert ve.max_relative_creep_error(prony, ve.ca_mortar_fm(55.0, table=table), _creep_times()) < CONVERSION_CREEP_TOL
    with pytest.raises(ValueError, match="temperature_C"):
        ve.ca_mortar_prony(70.0, table=table)
    with pytest.raises(ValueError, match="table3"):
        ve.ca_mortar_prony(20.0, "table3", table=table)


def test_user_table_with_a_list_of_the_wrong_length_names_it():
    doc = {"temperatures_C": [-20.0, 0.0],
           "fractional_maxwell": {"E_MPa": [46.5, 27.9], "eta_MPa_s_alpha": [268.7, 477.4], "alpha": [0.25, 0.32]},
           "zener": {"E1_MPa": [34.2, 23.5], "E2_MPa": [45.3], "lambda_MPa_s": [245.2, 399.3]}}
    assert len(ve.parse_ca_mortar_table({k: doc[k] for k in ("temperatures_C", "fractional_maxwell")}).fm) == 2
    with pytest.raises(ValueError, match=r"\[zener\] E2_MPa has 1 entries for 2 temperatures_C"):
        ve.parse_ca_mortar_table(doc, "user.toml")


def test_ca_mortar_prony_public_api():
    paper = ve.ca_mortar_prony(20.0, source="table3")
    assert paper.youngs_modulus == pytest.approx(23.156e6)  # Table 3, 20 C, in Pa
    assert paper.tau == ve.DEFAULT_PRONY_TAU and len(paper.g) == 7
    with pytest.raises(dataclasses.FrozenInstanceError):
        paper.youngs_modulus = 1.0
    with pytest.raises(ValueError, match="temperature_C"):
        ve.ca_mortar_prony(25.0, source="table3")
    with pytest.raises(ValueError, match="source"):
        ve.ca_mortar_prony(20.0, source="paper")
    ours = ve.ca_mortar_prony(33.3)
    assert isinstance(ours, ve.PronySeries) and 1e6 < ours.youngs_modulus < 1e8  # Pa, not MPa


def test_ca_mortar_material_for_the_solver():
    mat = ve.ca_mortar_material(20.0, "table3")
    prony = ve.ca_mortar_prony(20.0, "table3")
    assert (mat.youngs_modulus, mat.prony_g, mat.prony_tau) == (prony.youngs_modulus, prony.g, prony.tau)
    assert (mat.poisson, mat.density) == (0.45, 1800.0)  # Table 7
    t = np.logspace(-2, 4, 7)
    np.testing.assert_allclose([mat.relaxation_modulus(ti) for ti in t], prony.relaxation_modulus(t), rtol=1e-14)


# --- CSV and CLI ----------------------------------------------------------------------------------


def test_read_creep_csv(tmp_path):
    path = tmp_path / "creep.csv"
    path.write_text("t [s],J [1/MPa]\n10,0.05\n1,0.04\n100,0.06\n")
    t, j = ve.read_creep_csv(path)
    np.testing.assert_array_equal(t, [1.0, 10.0, 100.0])
    np.testing.assert_allclose(j, [0.04e-6, 0.05e-6, 0.06e-6])  # 1/MPa -> 1/Pa
    strain = tmp_path / "strain.csv"
    strain.write_text("time,strain\n1,0.004\n2,0.005\n")
    _, j = ve.read_creep_csv(strain, stress=0.1e6)
    np.testing.assert_allclose(j, [0.04e-6, 0.05e-6])
    with pytest.raises(ValueError, match="stress"):
        ve.read_creep_csv(strain)
    bad = tmp_path / "bad.csv"
    bad.write_text("# my test\nt [s],J [1/MPa]\n1,0.04\n2,abc\n")  # row = line number in the file
    with pytest.raises(ValueError, match=r"row 4, column 'J \[1/MPa\]': 'abc'"):
        ve.read_creep_csv(bad)
    neg = tmp_path / "neg.csv"
    neg.write_text("t,J\n-1,0.04\n")
    with pytest.raises(ValueError, match="column 't'.*>= 0"):
        ve.read_creep_csv(neg)
    nocol = tmp_path / "nocol.csv"
    nocol.write_text("t,deformation\n1,0.04\n")
    with pytest.raises(ValueError, match="no compliance column.*'deformation'"):
        ve.read_creep_csv(nocol)


def test_cli_materials(capsys):
    assert main(["materials", "--temperature-c", "20"]) == 0
    out = capsys.readouterr().out
    assert "Table 3" in out and "fractional Maxwell" in out and "Zener" in out
    assert main(["materials", "--temperature-c", "41"]) == 2
    assert "temperature_C" in capsys.readouterr().err


def test_cli_fit_plot(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    t = np.linspace(1.0, 3000.0, 40)
    j = ve.ca_mortar_fm(20.0).creep_compliance(t) * ve.MPA  # 1/MPa
    csv_path = tmp_path / "mine.csv"
    csv_path.write_text("t [s],J [1/MPa]\n" + "".join(f"{a},{b}\n" for a, b in zip(t, j)))
    assert main(["fit-plot", "--out", str(tmp_path / "plots"), "--csv", str(csv_path)]) == 0
    assert (tmp_path / "plots" / "ca_mortar_creep_fits.png").stat().st_size > 10_000
    assert "mine.csv" in capsys.readouterr().out
