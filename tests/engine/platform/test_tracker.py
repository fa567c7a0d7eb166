"""The tilt tracker: its LQR design against Riccati solutions by hand, then its behaviour.

Hand cases (python-control's solvers through the typed wrappers the design uses):
- continuous scalar ẋ = u, J = ∫ q x² + r u²: S = √(q r), K = √(q/r);
- continuous double integrator ẍ = u, Q = I, R = 1: S = [[√3, 1], [1, √3]], K = [1, √3];
- discrete scalar x⁺ = x + u, J = Σ q x² + r u²: S² − qS − qr = 0, so with q = r = 1
  S = (1 + √5)/2 (the golden ratio φ) and K = S/(r + S) = 1/φ = 0.618;
- discrete scalar x⁺ = a x + b u (the tilt error model without the integral):
  S = q + a²S − (abS)²/(r + b²S), K = abS/(r + b²S), solved by hand below.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from engine.params import ParamError
from engine.platform.tracker import (
    TiltTracker,
    TrackerKind,
    TrackerParams,
    continuous_lqr,
    design_gains,
    design_lqr_gains,
    discrete_lqr,
    make_tracker,
    tilt_error_model,
)

D = math.radians
DT = 0.001


def test_continuous_scalar_lqr_is_sqrt_qr() -> None:
    q, r = 4.0, 0.25
    k, s = continuous_lqr(np.array([[0.0]]), np.array([[1.0]]), np.array([[q]]), np.array([[r]]))
    assert s[0, 0] == pytest.approx(math.sqrt(q * r), rel=1e-9)  # 1.0
    assert k[0, 0] == pytest.approx(math.sqrt(q / r), rel=1e-9)  # 4.0


def test_continuous_double_integrator_riccati_by_hand() -> None:
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([[0.0], [1.0]])
    k, s = continuous_lqr(a, b, np.eye(2), np.array([[1.0]]))
    r3 = math.sqrt(3.0)
    assert s == pytest.approx(np.array([[r3, 1.0], [1.0, r3]]), abs=1e-9)
    assert k == pytest.approx(np.array([[1.0, r3]]), abs=1e-9)


def test_discrete_scalar_lqr_is_the_golden_ratio() -> None:
    k, s, poles = discrete_lqr(
        np.array([[1.0]]), np.array([[1.0]]), np.array([[1.0]]), np.array([[1.0]])
    )
    phi = (1.0 + math.sqrt(5.0)) / 2.0
    assert s[0, 0] == pytest.approx(phi, rel=1e-9)
    assert k[0, 0] == pytest.approx(1.0 / phi, rel=1e-9)
    assert abs(poles[0]) == pytest.approx(1.0 - 1.0 / phi, rel=1e-9)  # 0.382


def test_tilt_error_model_by_hand_and_its_scalar_lqr() -> None:
    a_m, b_m = tilt_error_model(0.02, DT)
    a = math.exp(-0.05)  # e^(−dt/τ) = 0.951229
    assert a_m == pytest.approx(np.array([[a, 0.0], [DT, 1.0]]), abs=1e-15)
    assert b_m == pytest.approx(np.array([[1.0 - a], [0.0]]), abs=1e-15)
    # The error channel alone, q = r = 1: S = 1 + a²S − (abS)²/(1 + b²S). Clearing the
    # denominator: b²S² + (1 − a² − b²)S − 1 = 0.
    b = 1.0 - a
    s_hand = (-(1 - a * a - b * b) + math.sqrt((1 - a * a - b * b) ** 2 + 4 * b * b)) / (2 * b * b)
    k_hand = a * b * s_hand / (1.0 + b * b * s_hand)
    k, s, _ = discrete_lqr(np.array([[a]]), np.array([[b]]), np.eye(1), np.eye(1))
    assert s[0, 0] == pytest.approx(s_hand, rel=1e-9)
    assert k[0, 0] == pytest.approx(k_hand, rel=1e-9)


def test_default_lqr_design() -> None:
    p = TrackerParams()
    gains = design_lqr_gains(p, DT)
    # Q on the error: g² q_accel + q_tilt = 96.17·25 + 820.7 = 3225 rad⁻², R = 3283 rad⁻².
    q_err = 9.80665**2 * p.q_accel + p.q_tilt
    assert q_err == pytest.approx(3224.9, rel=1e-3)
    a, b = tilt_error_model(p.actuator_lag_s, DT)
    k = np.array([[gains.k_err, gains.k_int]])
    poles = np.linalg.eigvals(a - b @ k)
    assert sorted(abs(x) for x in poles) == pytest.approx(
        sorted(abs(x) for x in gains.closed_loop_poles), rel=1e-9
    )
    assert all(abs(x) < 1.0 for x in poles)
    assert 0.3 < gains.k_err < 0.6 and 2.0 < gains.k_int < 5.0  # gentle on encoder noise
    # Integral action on a first-order plant: the slow pole sets how fast a sag is removed.
    slow = max(abs(x) for x in poles)
    assert 0.2 < -DT / math.log(slow) < 1.0  # its time constant [s]


def test_pid_gains_and_their_poles() -> None:
    gains = design_gains(TrackerParams(kind="pid"), DT)
    assert (gains.k_err, gains.k_int, gains.k_rate) == (0.5, 2.0, 0.0)
    assert all(abs(p) < 1.0 for p in gains.closed_loop_poles)
    with pytest.raises(ParamError, match="unstable"):
        design_gains(TrackerParams(kind="pid", pid_kp=100.0, pid_kd=0.5), DT)
    with pytest.raises(ParamError, match="kind"):
        TrackerParams(kind="mpc")  # type: ignore[arg-type]


def simulate(
    tracker: TiltTracker,
    targets: list[tuple[float, float]],
    lag_s: float = 0.02,
    sag: float = 0.0,
) -> list[tuple[float, float]]:
    """Pitch axis only: the deck follows the command through a first-order lag (and a sag).

    Returns (command, measured) per tick; ``targets`` are (r, ṙ) per tick.
    """
    a = math.exp(-DT / lag_s)
    y = 0.0
    out = []
    tracker.reset(0.0, 0.0)
    for r, rate in targets:
        c, _ = tracker.update(r, rate, 0.0, 0.0, y, 0.0)
        y = a * y + (1.0 - a) * (c - sag)
        out.append((c, y))
    return out


@pytest.mark.parametrize("kind", ["lqr", "pid"])
def test_a_ramp_is_tracked_without_lag_and_a_sag_is_integrated_away(kind: TrackerKind) -> None:
    tracker = make_tracker(TrackerParams(kind=kind), DT)
    rate = D(2.5)
    ramp = [(rate * k * DT, rate) for k in range(2000)] + [(rate * 2.0, 0.0)] * 3000
    hist = simulate(tracker, ramp)
    # Feedforward c = r + τṙ inverts the lag: after the start-up transient (the first tick
    # cannot know the rate) the deck is on the ramp to within a few µrad.
    errs = [abs(y - r) for (_, y), (r, _) in zip(hist[200:2000], ramp[200:2000], strict=True)]
    assert max(errs) < D(0.005)
    assert abs(hist[-1][1] - rate * 2.0) < D(0.001)
    # A drive that settles 0.06° short (0.2 mm at the 0.2 m lever): the integral removes it.
    sagging = simulate(
        make_tracker(TrackerParams(kind=kind), DT), [(D(2.0), 0.0)] * 8000, sag=D(0.06)
    )
    assert abs(sagging[-1][1] - D(2.0)) < D(0.002)


def test_saturation_and_no_windup() -> None:
    p = TrackerParams()
    tracker = make_tracker(p, DT)
    # A target beyond the command limit for 5 s, then back to 5°.
    far = [(D(15.0), 0.0)] * 5000 + [(D(5.0), 0.0)] * 8000
    hist = simulate(tracker, far)
    cmds = [c for c, _ in hist]
    assert max(cmds) <= p.command_limit_rad + 1e-15
    steps = [abs(b - a) for a, b in itertools.pairwise(cmds)]
    assert max(steps) <= p.command_rate_limit_radps * DT + 1e-15
    assert tracker.saturated_ticks > 4000
    # Without anti-windup the integral would have grown for 5 s at up to 5° of error and
    # driven the deck far below 5° on the way back; here it undershoots by < 0.05°.
    after = [y for _, y in hist[5000:]]
    assert min(after) > D(5.0) - D(0.05)
    assert abs(after[-1] - D(5.0)) < D(0.001)
