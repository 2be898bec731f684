"""Element values at hand-picked instants (docs/method.md §1), written from the formula:
ds = (H/2)(1 - cos(pi tau'/T)) inside the window, 0 before, H after; the derivatives are
zero outside the window; the linear element ramps at H/T."""

from __future__ import annotations

import math

import numpy as np
import pytest

from harmonic_gait.gait.elements import Element, element_value, evaluate_element
from harmonic_gait.gait.pose import INDEX

T_B, T, H = 0.5, 2.0, 0.3


def test_harmonic_at_quarter_half_and_three_quarters_of_the_window() -> None:
    e = Element("com_y", T_B, T, H)
    w = math.pi / T
    for frac in (0.25, 0.5, 0.75):
        tau = T_B + frac * T
        pos, vel, acc = e.evaluate(tau)
        assert float(pos) == pytest.approx(0.5 * H * (1 - math.cos(math.pi * frac)), abs=1e-15)
        assert float(vel) == pytest.approx(0.5 * H * w * math.sin(math.pi * frac), abs=1e-15)
        assert float(acc) == pytest.approx(0.5 * H * w * w * math.cos(math.pi * frac), abs=1e-15)
        assert e.value(tau) == pytest.approx(float(pos), abs=1e-15)


@pytest.mark.parametrize("kind", ["harmonic", "linear"])
def test_outside_the_window_the_change_is_zero_then_held_and_nothing_moves(kind: str) -> None:
    e = Element("swing_z", T_B, T, H, kind=kind)
    tau = np.array([-3.0, 0.0, T_B, T_B + T, T_B + T + 1e-9, 10.0, 1e6])
    pos, vel, acc = e.evaluate(tau)
    np.testing.assert_array_equal(pos, [0.0, 0.0, 0.0, H, H, H, H])
    np.testing.assert_array_equal(vel, np.zeros(7))
    np.testing.assert_array_equal(acc, np.zeros(7))
    assert [e.value(float(x)) for x in tau] == [0.0, 0.0, 0.0, H, H, H, H]


def test_linear_ramp_inside_its_window() -> None:
    e = Element("swing_x", T_B, T, H, kind="linear")
    tau = T_B + np.array([0.1, 0.7, 1.9])
    pos, vel, acc = e.evaluate(tau)
    np.testing.assert_allclose(pos, H * (tau - T_B) / T, rtol=1e-15)
    np.testing.assert_array_equal(vel, np.full(3, H / T))
    np.testing.assert_array_equal(acc, np.zeros(3))
    assert element_value(True, T_B, T, H, T_B + 0.7) == pytest.approx(H * 0.7 / T, rel=1e-15)


def test_scalar_and_vector_paths_agree_everywhere() -> None:
    tau = np.linspace(-1.0, 4.0, 1001)
    for linear in (False, True):
        pos, _, _ = evaluate_element("linear" if linear else "harmonic", T_B, T, H, tau)
        scalar = np.array([element_value(linear, T_B, T, H, float(x)) for x in tau])
        np.testing.assert_allclose(scalar, pos, atol=1e-15)


def test_amplitude_end_and_column() -> None:
    e = Element("body_roll", 2.25, 0.5, 0.05)
    assert pytest.approx(0.025) == e.A and e.t_end == pytest.approx(2.75)
    assert e.index == INDEX["body_roll"] == 8


def test_integer_times_give_the_same_values_as_floats() -> None:
    e = Element("com_x", 0, 2, 1)
    for tau in (0, 1, 2, 3):
        assert tuple(map(float, e.evaluate(tau))) == tuple(map(float, e.evaluate(float(tau))))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"component": "swing_w"}, "unknown component 'swing_w'"),
        ({"T": 0.0}, "element swing_z: T = 0.0, must be > 0"),
        ({"T": 0.0, "name": "lift"}, "element lift: T = 0.0, must be > 0"),
        ({"T": math.inf, "name": "lift"}, "element lift: T = inf, must be > 0"),
        ({"T": -1.0, "name": "lift"}, "element lift: T = -1.0, must be > 0"),
        ({"kind": "cubic"}, "element kind 'cubic': must be one of ('harmonic', 'linear')"),
    ],
)
def test_bad_elements_say_what_is_wrong(kwargs: dict, message: str) -> None:
    args = {"component": "swing_z", "t_b": 0.0, "T": 1.0, "H": 0.1} | kwargs
    with pytest.raises(ValueError) as info:
        Element(**args)
    assert str(info.value) == message
