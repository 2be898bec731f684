"""Gait files: presets, overrides, round trip, and every validation error as one clear line."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from harmonic_gait.cli import main
from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.gaitfile import (
    load_gait,
    load_preset,
    parse_override,
    preset_names,
    preset_text,
)
from harmonic_gait.gait.walk import plan_walk


def _paper_with(tmp_path: Path, edit: str, name: str = "bad.toml") -> Path:
    """The paper preset with ``edit`` (TOML lines) replacing/adding keys."""
    data = tomllib.loads(preset_text("paper"))
    patch = tomllib.loads(edit)
    for table, values in patch.items():
        if isinstance(values, list):
            data[table] = values
        else:
            data.setdefault(table, {}).update(values)
    path = tmp_path / name
    import tomli_w

    path.write_text(tomli_w.dumps(data))
    return path


def test_preset_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "paper.toml"
    assert main(["preset", "paper", "-o", str(path)]) == 0
    gait = load_gait(path)
    assert gait.gait.step_length == 0.4 and gait.gait.speed == 0.08
    saved = tmp_path / "again.toml"
    gait.save(saved)
    again = load_gait(saved)
    np.testing.assert_array_equal(plan_walk(again).frames().pose, plan_walk(gait).frames().pose)


def test_overrides_parse_toml_values() -> None:
    assert parse_override("speed=0.1") == ("speed", 0.1)
    assert parse_override("first_swing=right") == ("first_swing", "right")
    assert parse_override("turns=[0.1, 0.2]") == ("turns", [0.1, 0.2])
    gait = load_preset("paper", {"speed": 0.1, "timing.lift.t_b": 2.0})
    assert gait.gait.speed == 0.1 and gait.timing.lift.t_b == 2.0


CASES = [
    # (TOML edit, field named in the message, a fragment of what is allowed)
    ("[timing]\nlift = { t_b = 2.25, T = 0.0 }", "timing.lift.T", "greater than 0"),
    ("[timing]\nlift = { t_b = 4.8, T = 0.5 }", "timing.lift", "must end within its module"),
    (
        "[timing]\ntransfer = { t_b = -1.0, T = 0.5 }",
        "timing.transfer.t_b",
        "greater than or equal to 0",
    ),
    (
        "[[element]]\ncomponent = 'swing_w'\nt_b = 1.0\nT = 1.0\nH = 0.1",
        "element.0.component",
        "valid: swing_x",
    ),
    ("[gait]\nstep_lenght = 0.4", "gait.step_lenght", "valid keys here: name, step_length"),
    ("[gait]\nspeed = nan", "gait.speed", "finite"),
    ("[gait]\nlift_height = inf", "gait.lift_height", "finite"),
    ("[gait]\nspeed = -0.08", "gait.speed", "greater than 0"),
    (
        "[[element]]\ncomponent = 'swing_z'\nt_b = 4.6\nT = 0.3\nH = -0.01\nmodules = 'all'",
        "swing_z",
        "below the ground",
    ),
    ("[gait]\nfoot_spacing = 0.12", "gait.foot_spacing", "foot_width"),
    (
        "[[element]]\ncomponent = 'com_x'\nt_b = 4.0\nT = 2.0\nH = 0.01",
        "element.0",
        "must end within its module",
    ),
    ("[gait]\nturn_per_step = 0.6", "gait.turn_per_step", "feet cross"),
    ("[gait]\nk_h = 1.5", "gait.k_h", "less than or equal to 1"),
]


@pytest.mark.parametrize(("edit", "field", "allowed"), CASES)
def test_bad_gait_file_is_one_clear_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], edit: str, field: str, allowed: str
) -> None:
    path = _paper_with(tmp_path, edit)
    rc = main(["info", "--gait", str(path)])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert "\n" not in err and "Traceback" not in err
    assert str(path) in err
    assert field in err
    assert allowed in err


def test_gait_file_errors_are_whole(tmp_path: Path) -> None:
    """The error of a bad gait file field by field: the file, the dotted field, the value
    (tables and lists shown as ``{...}`` and ``[...]``, a missing key as ``None``) and
    what is allowed, the valid keys of an unknown one listed from the schema itself."""
    from harmonic_gait.gait.gaitfile import ExtraElement, GaitParams, load_gait

    def keys(model: type) -> str:
        return ", ".join(k for k in model.model_fields if k != "source")

    cases = [
        (
            "[gait]\nstep_lenght = 0.4",
            ("gait.step_lenght", 0.4, f"unknown key; valid keys here: {keys(GaitParams)}"),
        ),
        (
            "[[element]]\ncomponent = 'com_x'\nt_b = 1.0\nT = 1.0\nH = 0.01\ncolour = 1",
            ("element.0.colour", 1, f"unknown key; valid keys here: {keys(ExtraElement)}"),
        ),
        (
            "[extra]\nx = 1",
            ("extra", "{...}", "unknown key; valid keys here: gait, timing, element"),
        ),
        ("[gait]\nspeed = { a = 1 }", ("gait.speed", "{...}", "Input should be a valid number")),
        ("[gait]\nspeed = [1, 2]", ("gait.speed", "[...]", "Input should be a valid number")),
        (
            "[[element]]\nt_b = 1.0\nT = 1.0\nH = 0.1",
            ("element.0.component", None, "required key is missing"),
        ),
    ]
    for edit, expected in cases:
        path = _paper_with(tmp_path, edit)
        with pytest.raises(ConfigError) as err:
            load_gait(path)
        got = (err.value.source, err.value.field, err.value.value, err.value.allowed)
        assert got == (str(path), *expected), edit
    # a validator's own message, without pydantic's "Value error, " before it
    path = _paper_with(tmp_path, "[gait]\nturns = [0.1, 2.0]")
    with pytest.raises(ConfigError) as err:
        load_gait(path)
    got = (err.value.field, err.value.value, err.value.allowed)
    assert got == ("gait.turns", "[...]", "turns[1] = 2.0: each turn must be in [-1, 1] rad")


def test_overrides_and_reading_from_python(tmp_path: Path) -> None:
    """``--set`` text splits at its first ``=``; a gait file read with overrides has them;
    a missing file says it was the gait file; a literal other than the component keeps
    pydantic's text; a gait written and read back keeps the file it came from."""
    from harmonic_gait.gait.gaitfile import _rounded, load_gait, parse_override
    from harmonic_gait.gait.pose import COMPONENTS

    assert parse_override("gait.name = a=b") == ("gait.name", "a=b")
    assert parse_override("gait.speed=0.1") == ("gait.speed", 0.1)
    with pytest.raises(ConfigError) as err:
        parse_override("nonsense")
    got = (err.value.source, err.value.field, err.value.value, err.value.allowed)
    assert got == ("--set", "nonsense", "nonsense", "expected KEY=VALUE, e.g. --set speed=0.1")
    path = _paper_with(tmp_path, "[gait]\nspeed = 0.08")
    assert load_gait(path, {"gait.speed": 0.1}).gait.speed == 0.1
    assert load_gait(path).as_written().source == str(path)
    with pytest.raises(ConfigError) as err:
        load_gait(tmp_path / "none.toml")
    assert err.value.allowed.startswith("cannot read gait file: ")
    kind = "[[element]]\ncomponent = 'com_x'\nt_b = 1.0\nT = 1.0\nH = 0.01\nkind = 'wobble'"
    with pytest.raises(ConfigError) as err:
        load_gait(_paper_with(tmp_path, kind))
    assert err.value.field == "element.0.kind"
    assert err.value.allowed == "Input should be 'harmonic', 'linear' or 'bump'"
    with pytest.raises(ConfigError) as err:
        load_gait(_paper_with(tmp_path, "[[element]]\ncomponent = 'tail'\nt_b = 1.0\nT = 1.0"))
    assert err.value.allowed == f"unknown component; valid: {', '.join(COMPONENTS)}"
    # a window rounds by its ends, and never to no length
    assert _rounded({"t_b": 1.0000004, "T": 1e-9}) == {"t_b": 1.0, "T": 1e-6}
    assert _rounded({"t_b": 0.1234564, "T": 0.2}) == {"t_b": 0.123456, "T": 0.2}


def test_bad_override_on_command_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["frames", "--set", "speed=-1", "-o", "x.csv"]) == 2
    err = capsys.readouterr().err
    assert "gait.speed = -1" in err and "greater than 0" in err
    assert main(["info", "--set", "nonsense"]) == 2
    assert "expected KEY=VALUE" in capsys.readouterr().err
    assert main(["info", "--preset", "nope"]) == 2
    assert f"available: {', '.join(sorted(preset_names()))}" in capsys.readouterr().err
    assert main(["info", "--set", "gait.speed.x=1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "gait.speed is a value, not a table" in err
    assert main(["info", "--set", "element.0.H=1"]) == 2
    assert "no element '0'; there are 0" in capsys.readouterr().err


def test_missing_and_malformed_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", "--gait", str(tmp_path / "none.toml")]) == 2
    assert "cannot read" in capsys.readouterr().err
    broken = tmp_path / "broken.toml"
    broken.write_text("[gait\nspeed = ")
    assert main(["info", "--gait", str(broken)]) == 2
    assert "not valid TOML" in capsys.readouterr().err


def test_library_raises_config_error_with_fields() -> None:
    with pytest.raises(ConfigError) as info:
        load_preset("paper", {"steps": -3})
    assert info.value.field == "gait.steps" and info.value.value == -3


def _floats(value: object) -> list[float]:
    """Every float of a parsed TOML document."""
    if isinstance(value, dict):
        return [x for v in value.values() for x in _floats(v)]
    if isinstance(value, list):
        return [x for v in value for x in _floats(v)]
    return [value] if isinstance(value, float) else []


def test_written_gait_file_has_no_float_noise_or_denormals(tmp_path: Path) -> None:
    from decimal import Decimal

    noisy = {
        "speed": 0.1,
        "step_length": 0.35,
        "timing.module_duration": 5 + 1e-15,  # 5.000000000000001
        "timing.lift.t_b": 1.5e-323,  # a denormal (issue 10)
        "timing.transfer.T": 0.1 * 3,  # 0.30000000000000004
        "com_shift": 0.1 + 0.2,
        "body_tilt": -1e-17,
        "timing.com_return": {"t_b": 3.0000015, "T": 1.9999985},  # ends at 5
        "turns": [0.1 * 3, -0.2 / 3, 0.0],
        "steps": 3,
    }
    gait = load_preset("paper", noisy)
    path = gait.save(tmp_path / "noisy.toml")
    text = path.read_text()
    assert text.startswith("# harmonic-gait gait file") and "rounded to 1e-6" in text
    values = _floats(tomllib.loads(text))
    assert len(values) > 30
    for v in values:
        assert not (0.0 < abs(v) < 1e-300), v  # no denormal
        assert Decimal(repr(v)).as_tuple().exponent >= -6, v  # at most 6 decimals
        assert repr(v) != "-0.0"
    assert "module_duration = 5.0\n" in text and "com_shift = 0.3\n" in text
    back = load_gait(path)
    assert back.timing.lift.t_b == 0.0 and back.gait.body_tilt == 0.0
    # a window that ended with its module still does
    assert back.timing.com_return.t_b + back.timing.com_return.T == pytest.approx(5.0, abs=1e-12)
    # every parameter moved by at most 5e-7: the frames agree to a few times that
    a, b = plan_walk(gait).frames(), plan_walk(back).frames()
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_allclose(b.pose, a.pose, rtol=0, atol=5e-6)
    # written again, the file is the same (rounding is idempotent)
    assert back.to_toml() == text
    assert gait.as_written().to_dict() == back.to_dict()


def test_heading_is_an_angle_wrapped_into_plus_minus_pi(tmp_path) -> None:
    """A heading a hair past pi (as the file's 1e-6 rounding writes 3.1415926535897927)
    reads back as the same direction, not as an error."""
    import math

    gait = load_preset("paper", {"heading": math.pi - 1e-16})
    path = tmp_path / "g.toml"
    path.write_text(gait.to_toml(), encoding="utf-8")
    back = load_gait(path).gait.heading
    assert abs(back) <= math.pi
    assert math.cos(back) == pytest.approx(-1.0) and abs(math.sin(back)) < 1e-6
    assert load_preset("paper", {"heading": 3 * math.pi / 2}).gait.heading == pytest.approx(
        -math.pi / 2
    )
    with pytest.raises(ConfigError, match=r"gait\.heading"):
        load_preset("paper", {"heading": math.inf})
