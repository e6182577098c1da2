"""The controllers against the paper's equations, on scalars and batches."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from segway_mj.controllers import LQR, PPC, PPCGains, dlqr, lqr_step, ppc_step, rho
from segway_mj.controllers.ppc import MEMORY_SIZE, Signals

STEPS = {"compiled": ppc_step, "py_func": ppc_step.py_func}


def law(g, t, x1, x2, wheel_rate, mu, zeta, *, h=0.001, step=ppc_step):
    """One evaluation of the compiled law (or its source, ``step=ppc_step.py_func``):
    its signals and the memory after the period."""
    mem = np.full(MEMORY_SIZE, np.nan)
    mem[0], mem[1] = mu, zeta
    out = np.zeros(len(Signals._fields))
    tau = step(
        float(t), np.array([x1, x2, 0.0, wheel_rate]), mem, np.array([*g.as_tuple(), h]), out
    )
    assert tau == out[11]
    return Signals._make(out.tolist()), mem


def reference_ppc(g: PPCGains, t, x1, x2, wheel_rate, mu, zeta):
    """The law of docs/laws.md ("The controller") typed from the page, in the paper's forms."""
    rho1 = (g.rho1_0 - g.rho1_inf) * math.exp(-g.l1 * t) + g.rho1_inf
    rho2 = (g.rho2_0 - g.rho2_inf) * math.exp(-g.l2 * t) + g.rho2_inf
    z1 = x1 / rho1
    eps1 = math.log((1 + z1) / (1 - z1))
    alpha = -g.k1 * eps1 - mu
    z2 = (x2 - alpha - mu) / rho2
    eps2 = math.log((1 + z2) / (1 - z2))
    delta2 = 2 * math.cosh(eps2 / 2) ** 2
    eta = g.k2 * eps2 + g.gamma2 * delta2 * eps2 / (2 * rho2) + g.k_mu * mu * rho2 / delta2
    N = math.cosh(zeta) * math.sin(zeta)
    return dict(
        rho1=rho1,
        rho2=rho2,
        z1=z1,
        z2=z2,
        eps1=eps1,
        eps2=eps2,
        alpha=alpha,
        eta=eta,
        nussbaum=N,
        tau=N * eta,
        mu_dot=-g.k_mu * mu + g.gamma1 * math.tanh(wheel_rate),
        zeta_dot=delta2 / rho2 * eta * eps2,
    )


CASES = [
    (0.0, 0.349, 0.0, 0.0, 0.0, 0.0),
    (0.7, -0.2, 0.5, 1.5, 0.3, 1.2),
    (3.0, 0.05, -0.4, -3.0, -0.8, 2.6),
    (12.0, -1.0, 7.0, 0.1, 0.05, -0.7),
]


@pytest.mark.parametrize("kind", STEPS)
@pytest.mark.parametrize(("t", "x1", "x2", "wr", "mu", "zeta"), CASES)
def test_law_equals_the_equations(t, x1, x2, wr, mu, zeta, kind):
    g = PPCGains()
    got, _ = law(g, t, x1, x2, wr, mu, zeta, step=STEPS[kind])
    ref = reference_ppc(g, t, x1, x2, wr, mu, zeta)
    for name, value in ref.items():
        assert getattr(got, name) == pytest.approx(value, rel=1e-10, abs=1e-12), name


def test_hand_computed_first_step_from_20_degrees():
    """t = 0, θ = 20°, at rest, μ = ζ = 0, the paper's gains: worked by hand."""
    theta = math.radians(20.0)
    z1 = theta / 10.0  # ρ1(0) = 10
    eps1 = math.log((1 + z1) / (1 - z1))
    z2 = 10.0 * eps1 / 10.0  # (θ' + k1 ε1)/ρ2, θ' = 0, k1 = 10, ρ2(0) = 10
    eps2 = math.log((1 + z2) / (1 - z2))
    c = PPC()
    c.reset(control_period=0.001)
    tau = c(0.0, theta, 0.0, 0.0, 0.0)
    s = Signals._make(c.internal_values())
    assert s.z1 == pytest.approx(0.034906585, rel=1e-8)
    assert s.z2 == pytest.approx(z2, rel=1e-12) and s.eps2 == pytest.approx(eps2, rel=1e-12)
    assert tau == 0.0  # N(0) = 0: the first torque is zero
    assert s.eta > 0
    # ζ' = (δ2/ρ2) η ε2 > 0 moves ζ into (0, π) where N > 0: the gain finds its sign.
    assert c.zeta > 0 and math.cosh(c.zeta) * math.sin(c.zeta) > 0
    assert c.mu == 0.0  # θw' = 0


def test_states_integrate_once_per_control_period():
    g = PPCGains(zeta0=0.5, mu0=0.2)
    c = PPC(g)
    c.reset(control_period=0.01)
    s, mem = law(g, 0.0, 0.1, 0.2, 0.7, 0.2, 0.5, h=0.01)
    c(0.0, 0.1, 0.2, 0.0, 0.7)
    assert (c.mu, c.zeta) == (mem[0], mem[1])
    assert c.mu == pytest.approx(0.2 + 0.01 * s.mu_dot, rel=1e-14)
    assert c.zeta == pytest.approx(0.5 + 0.01 * s.zeta_dot, rel=1e-14)


def test_rho_decays_from_rho0_to_rho_inf():
    assert rho(10.0, 2.5, 1.0, 0.0) == 10.0
    assert rho(10.0, 2.5, 1.0, 50.0) == pytest.approx(2.5)
    t = np.linspace(0, 10, 101)
    assert np.all(np.diff(rho(10.0, 2.5, 1.0, t)) < 0)


def test_nussbaum_gain_changes_sign_at_multiples_of_pi():
    zeta = np.array([0.5, math.pi - 0.1, math.pi + 0.1, 2 * math.pi - 0.1, 2 * math.pi + 0.1])
    signals = [law(PPCGains(), 0.0, 0.1, 0.0, 0.0, 0.0, z)[0] for z in zeta]
    nussbaum = np.array([s.nussbaum for s in signals])
    assert list(np.sign(nussbaum)) == [1, 1, -1, -1, 1]
    np.testing.assert_allclose(nussbaum, np.cosh(zeta) * np.sin(zeta), rtol=1e-14)
    assert all(np.sign(s.tau) == np.sign(s.nussbaum) * np.sign(s.eta) for s in signals)


def test_the_controllers_implement_the_protocol():
    from segway_mj.controllers import Controller

    assert isinstance(PPC(), Controller)
    assert isinstance(LQR(np.zeros(4)), Controller)
    assert not isinstance(object(), Controller)


def test_leaving_the_envelope_is_an_event_never_nan():
    c = PPC()
    c.reset(control_period=0.001)
    c(0.0, 0.1, 0.0, 0.0, 0.0)
    tau = c(0.5, 11.0, 0.0, 0.0, 0.0)  # |θ| > ρ1(0.5) ≈ 7: z1 > 1
    assert math.isfinite(tau)
    kinds = [e[1] for e in c.events()]
    assert "z1_envelope_left" in kinds
    assert c.events()[0][0] == 0.5
    c(0.6, 12.0, 0.0, 0.0, 0.0)
    assert [e[1] for e in c.events()].count("z1_envelope_left") == 1  # reported once


def test_torque_is_finite_for_any_zeta():
    c = PPC(zeta0=1e6)
    c.reset(control_period=0.001)
    assert math.isfinite(c(0.0, 0.3, 2.0, 0.0, 0.0))


_finite = st.floats(-1e3, 1e3, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(
    t=st.floats(0.0, 100.0),
    s=st.lists(st.floats(-3.0, 3.0), min_size=4, max_size=4),
    mu=_finite,
    zeta=st.floats(-200.0, 200.0),
    rho=st.tuples(st.floats(0.05, 20.0), st.floats(0.01, 1.0)),
    k=st.lists(st.floats(0.0, 1e3), min_size=7, max_size=7),
)
def test_compiled_law_equals_its_source_bit_for_bit(t, s, mu, zeta, rho, k):
    """The compiled law and the same source run by CPython: identical signals and memory,
    states and gains drawn at random (inside and outside the envelope)."""
    r0, frac = rho
    g = PPCGains(
        rho1_0=r0,
        rho1_inf=r0 * frac,
        l1=k[0] / 100,
        rho2_0=r0 * 2,
        rho2_inf=r0 * frac,
        l2=k[1] / 100,
        k1=k[2],
        k2=k[3],
        k_mu=k[4] / 10,
        gamma1=k[5],
        gamma2=k[6] / 100,
    )
    outs = []
    for step in STEPS.values():
        mem = np.array([mu, zeta, np.nan, np.nan, np.nan, np.nan])
        out = np.zeros(len(Signals._fields))
        tau = step(t, np.array(s), mem, np.array([*g.as_tuple(), 0.001]), out)
        outs.append((tau, out, mem))
    (ta, oa, ma), (tb, ob, mb) = outs
    assert ta == tb or (math.isnan(ta) and math.isnan(tb))
    np.testing.assert_array_equal(oa, ob)
    np.testing.assert_array_equal(ma, mb)


def test_lqr_law_is_the_lqr():
    K = np.array([-1000.0, -300.0, -20.0, -50.0])
    s = np.array([0.1, -0.3, 2.0, 0.7])
    lqr = LQR(K)
    expected = lqr(0.0, *map(float, s))
    assert expected == -(K @ s)
    for step in (lqr_step, lqr_step.py_func):
        assert step(0.0, s, np.zeros(0), lqr.compiled().params, np.zeros(0)) == expected


def test_lqr_holds_one_gain_row():
    assert LQR(np.ones((1, 4))).K.shape == (4,)
    for bad in (np.ones((2, 4)), np.ones(3), np.array([1.0, 2.0, np.nan, 4.0])):
        with pytest.raises(ValueError, match="4 finite gains"):
            LQR(bad)


def test_importing_the_controllers_does_not_import_mujoco():
    code = (
        "import sys, segway_mj, segway_mj.controllers; "
        "assert 'mujoco' not in sys.modules, 'mujoco imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_gains_validate():
    with pytest.raises(ValueError, match="rho1_0"):
        PPCGains(rho1_0=-1.0)
    with pytest.raises(ValueError, match="rho1_inf must be <= rho1_0"):
        PPCGains(rho1_0=1.0, rho1_inf=2.0)
    with pytest.raises(ValueError, match="k2"):
        PPCGains(k2=-5.0)


def test_dlqr_equals_scalar_closed_form():
    """x+ = a x + b u, cost q x² + r u²: P is the positive root of
    b² P² + (r − q b² − a² r) P − q r = 0 and K = a b P / (r + b² P)."""
    a, b, q, r = 1.05, 0.2, 3.0, 0.5
    K, P = dlqr(np.array([[a]]), np.array([[b]]), np.array([[q]]), np.array([[r]]))
    B2, B1, B0 = b * b, r - q * b * b - a * a * r, -q * r
    p = (-B1 + math.sqrt(B1 * B1 - 4 * B2 * B0)) / (2 * B2)
    assert P[0, 0] == pytest.approx(p, rel=1e-10)
    assert K[0, 0] == pytest.approx(a * b * p / (r + b * b * p), rel=1e-10)
