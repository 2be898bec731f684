"""Elements (docs/method.md §1): endpoints, continuity, derivatives, superposition."""

from __future__ import annotations

import math

import numpy as np
import pytest

from harmonic_gait.gait.elements import Element, element_value


@pytest.fixture(params=["harmonic", "linear"])
def element(request: pytest.FixtureRequest) -> Element:
    return Element("swing_z", t_b=2.25, T=0.5, H=0.04, kind=request.param)


def test_zero_before_window_and_holds_h_after(element: Element) -> None:
    tau = np.array([-1.0, 0.0, 2.0, 2.25, 2.75, 3.0, 100.0])
    pos, vel, _acc = element.evaluate(tau)
    np.testing.assert_array_equal(pos[:4], 0.0)
    np.testing.assert_array_equal(pos[4:], element.H)
    np.testing.assert_array_equal(vel[:4], 0.0)
    np.testing.assert_array_equal(vel[4:], 0.0)


def test_harmonic_matches_paper_formula_and_midpoint() -> None:
    e = Element("com_x", 0.0, 2.48, 0.4)
    tau = np.linspace(0.01, 2.47, 50)
    expected = 0.2 * (1 - np.cos(np.pi * tau / 2.48))
    np.testing.assert_allclose(e.evaluate(tau)[0], expected, rtol=0, atol=1e-15)
    assert e.evaluate(1.24)[0] == pytest.approx(0.2, abs=1e-15)
    assert e.A == 0.2


def test_position_and_velocity_continuous_at_window_edges(element: Element) -> None:
    eps = 1e-9
    for edge in (element.t_b, element.t_end):
        before, after = element.evaluate(np.array([edge - eps, edge + eps]))[0]
        assert abs(after - before) < 1e-9 * 1e3
    if element.kind == "harmonic":
        # velocity of the 1 - cos ramp is zero at both ends: C1 joins
        vel = element.evaluate(np.array([element.t_b + eps, element.t_end - eps]))[1]
        np.testing.assert_allclose(vel, 0.0, atol=1e-6)


def test_derivatives_against_finite_differences(element: Element) -> None:
    tau = np.linspace(element.t_b + 0.01, element.t_end - 0.01, 40)
    h = 1e-6
    pos_p = element.evaluate(tau + h)[0]
    pos_m = element.evaluate(tau - h)[0]
    _, vel, acc = element.evaluate(tau)
    np.testing.assert_allclose(vel, (pos_p - pos_m) / (2 * h), rtol=1e-6, atol=1e-9)
    vel_p = element.evaluate(tau + h)[1]
    vel_m = element.evaluate(tau - h)[1]
    np.testing.assert_allclose(acc, (vel_p - vel_m) / (2 * h), rtol=1e-5, atol=1e-7)


def test_scalar_path_equals_vectorised(element: Element) -> None:
    tau = np.linspace(-1, 4, 301)
    vec = element.evaluate(tau)[0]
    scalar = np.array([element.value(float(x)) for x in tau])
    np.testing.assert_allclose(scalar, vec, atol=1e-16)
    assert element_value(False, 0.0, 1.0, 2.0, 0.5) == pytest.approx(1.0)


def test_overlapping_elements_superpose() -> None:
    a = Element("swing_z", 2.25, 0.5, 0.04)
    b = Element("swing_z", 2.5, 0.75, -0.032)
    tau = np.linspace(2.0, 4.0, 201)
    total = a.evaluate(tau)[0] + b.evaluate(tau)[0]
    # inside the overlap both contribute; after both windows the changes add up
    assert total[-1] == pytest.approx(0.04 - 0.032, abs=1e-15)
    mid = 2.6
    assert a.value(mid) + b.value(mid) == pytest.approx(
        0.02 * (1 - math.cos(math.pi * 0.35 / 0.5)) - 0.016 * (1 - math.cos(math.pi * 0.1 / 0.75))
    )


def test_invalid_elements_rejected() -> None:
    with pytest.raises(ValueError, match="T = 0"):
        Element("swing_z", 0.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="unknown component"):
        Element("swing_w", 0.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="kind"):
        Element("swing_z", 0.0, 1.0, 1.0, kind="cubic")  # type: ignore[arg-type]


@pytest.mark.parametrize("kind", ["harmonic", "linear"])
def test_holds_h_exactly_from_the_end_of_its_window(kind: str) -> None:
    """At tau = t_b + T the element is done, though (t_b + T) - t_b falls an ulp short
    of T in floating point for these values."""
    e = Element("com_y", t_b=0.35, T=0.7, H=-0.29, kind=kind)  # type: ignore[arg-type]
    assert (e.t_end - e.t_b) < e.T  # the rounding this test is about
    pos, vel, acc = e.evaluate(np.array([e.t_end, e.t_end + 1.0]))
    np.testing.assert_array_equal(pos, e.H)
    np.testing.assert_array_equal(vel, 0.0)
    np.testing.assert_array_equal(acc, 0.0)
    assert e.value(e.t_end) == e.H
