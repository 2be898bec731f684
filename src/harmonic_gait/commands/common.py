"""What the subcommands share: the gait arguments, and one rule for checking flags.

Every flag is checked when the command line is parsed, before any work starts, by an
argparse ``type=`` function of this module: a wrong value is one line naming the flag,
the value and what is allowed (``hgait frames: error: argument --rate: '-200': Input
should be greater than 0``), exit code 2. Output flags follow one rule: ``-o FILE`` for a
file (its folder must exist, its suffix is checked), ``--out DIR`` for a folder (created
when written).
"""

from __future__ import annotations

import argparse
import contextlib
import socket
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, TypeVar

from pydantic import Field, TypeAdapter, ValidationError

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.gaitfile import (
    Gait,
    GaitParams,
    load_gait,
    load_preset,
    parse_override,
    preset_names,
    preset_text,
)
from harmonic_gait.io import check_input_file, check_output_file, check_output_folder

if TYPE_CHECKING:
    from harmonic_gait.robot.robotfile import Robot

T = TypeVar("T")


# -- argparse types: each turns the text of one flag into a value, or says why not ---------


def checked_by(check: Callable[[str], T]) -> Callable[[str], T]:
    """An argparse ``type=`` from a check that raises :class:`ConfigError`.

    argparse puts the flag in front of the message (``argument -o/--output: ...``), so the
    message keeps only the value and what is allowed.
    """

    def parse(text: str) -> T:
        try:
            return check(text)
        except ConfigError as exc:
            raise argparse.ArgumentTypeError(f"{exc.value!r}: {exc.allowed}") from None

    return parse


def value_type(annotation: Any) -> Callable[[str], Any]:
    """An argparse ``type=`` validating the text with pydantic, e.g. ``Annotated[int, Field(ge=1)]``.

    The message is pydantic's (``Input should be greater than 0``), as in gait files.
    """
    adapter: TypeAdapter[Any] = TypeAdapter(annotation)

    def parse(text: str) -> Any:
        try:
            return adapter.validate_strings(text)
        except ValidationError as exc:
            reason = exc.errors(include_url=False)[0]["msg"]
            raise argparse.ArgumentTypeError(f"{text!r}: {reason}") from None

    return parse


positive_int: Callable[[str], int] = value_type(Annotated[int, Field(ge=1)])
"""An integer >= 1 (a count of trials, jobs, a decimation)."""

nonnegative_int: Callable[[str], int] = value_type(Annotated[int, Field(ge=0)])
"""An integer >= 0 (a count of steps, a module index)."""

positive_float: Callable[[str], float] = value_type(
    Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
)
"""A finite number > 0 (a rate in [Hz], a duration in [s])."""

nonnegative_float: Callable[[str], float] = value_type(
    Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
)
"""A finite number >= 0 (a time in [s], a distance in [m])."""

port_number: Callable[[str], int] = value_type(Annotated[int, Field(ge=1, le=65535)])
"""A UDP port, 1-65535."""

port_or_any: Callable[[str], int] = value_type(Annotated[int, Field(ge=0, le=65535)])
"""A UDP port to bind, 0-65535; 0 lets the system pick a free one."""


def gait_value(name: str) -> Callable[[str], Any]:
    """An argparse ``type=`` for the ``[gait]`` key ``name``, with the gait file's own limits."""
    field = GaitParams.model_fields[name]
    return value_type(Annotated[(field.annotation, *field.metadata)])


def resolve_host(host: str, port: int = 0) -> None:
    """Look ``host`` up with :func:`socket.getaddrinfo`, before any socket is opened.

    Raises:
        argparse.ArgumentTypeError: the name does not resolve.
    """
    try:
        socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
    except socket.gaierror as exc:
        raise argparse.ArgumentTypeError(
            f"{host!r}: cannot resolve the host ({exc.strerror})"
        ) from None


def host_name(text: str) -> str:
    """An argparse ``type=``: a host name or address that resolves."""
    resolve_host(text)
    return text


def host_port(text: str) -> tuple[str, int]:
    """An argparse ``type=``: ``HOST:PORT`` (``[::1]:9870`` for IPv6), resolved up front."""
    host, sep, port_text = text.rpartition(":")
    host = host.removeprefix("[").removesuffix("]")
    if not sep or not host:
        raise argparse.ArgumentTypeError(f"{text!r}: expected HOST:PORT, e.g. 127.0.0.1:9870")
    try:
        port = port_number(port_text)
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: port {exc}") from None
    resolve_host(host, port)
    return host, port


def _known_preset(name: str) -> str:
    preset_text(name)  # raises ConfigError listing the presets
    return name


preset_name: Callable[[str], str] = checked_by(_known_preset)
"""An argparse ``type=``: the name of a shipped gait."""

input_file: Callable[[str], Path] = checked_by(check_input_file)
"""An argparse ``type=``: an existing file."""

output_folder: Callable[[str], Path] = checked_by(check_output_folder)
"""An argparse ``type=``: a folder that exists or can be created (``--out DIR``)."""


def output_file(suffixes: Sequence[str]) -> Callable[[str], Path]:
    """An argparse ``type=``: a file with one of ``suffixes`` in an existing, writable folder."""
    return checked_by(lambda text: check_output_file(text, suffixes))


@contextlib.contextmanager
def blame_flags(flags: Mapping[str, str]) -> Iterator[None]:
    """Name the flag behind a library call's error: ``{"fps": "--fps"}`` blames ``--fps``.

    A :class:`ConfigError` raised by a library call (source ``<library call>``) about a
    field of ``flags`` (or a part of it: ``camera`` covers ``camera.azimuth``) is raised
    again with the flag as its source.
    """
    try:
        yield
    except ConfigError as exc:
        flag = flags.get(exc.field.split(".")[0])
        if exc.source != "<library call>" or flag is None:
            raise
        raise ConfigError(flag, exc.field, exc.value, exc.allowed) from None


# -- output flags: -o FILE for a file, --out DIR for a folder ------------------------------


def add_output_file(
    parser: argparse.ArgumentParser,
    what: str,
    suffixes: Sequence[str],
    *,
    flags: Sequence[str] = ("-o", "--output"),
    required: bool = False,
    default: str | None = None,
) -> None:
    """A file output, ``-o FILE``: suffix and folder checked before any work.

    Args:
        parser: the subcommand's parser.
        what: what the file is, for the help text (``"frames file"``).
        suffixes: the suffixes the writer knows (``TABLE_SUFFIXES``).
        flags: the option strings; ``-o``/``--output`` for the command's main output.
        required: the flag must be given.
        default: what happens without the flag, for the help text.
    """
    help_text = f"{what}, {' or '.join(suffixes)}"
    if default is not None:
        help_text += f" (default: {default})"
    parser.add_argument(
        *flags, type=output_file(suffixes), metavar="FILE", required=required, help=help_text
    )


def add_output_folder(
    parser: argparse.ArgumentParser,
    what: str = "output folder",
    *,
    flag: str = "--out",
    default: str | None = None,
    default_help: str | None = None,
    required: bool = False,
) -> None:
    """A folder output, ``--out DIR``: created when written; checked before any work.

    Args:
        parser: the subcommand's parser.
        what: what the folder holds, for the help text.
        flag: the option string.
        default: the folder without the flag (checked like a given one).
        default_help: what happens without the flag, for the help text (default: ``default``).
        required: the flag must be given.
    """
    help_text = f"{what}, created if missing"
    shown = default_help or default
    if shown is not None:
        help_text += f" (default: {shown})"
    parser.add_argument(
        flag,
        type=output_folder,
        metavar="DIR",
        default=default,
        required=required,
        help=help_text,
    )


# -- the arguments every gait command takes ----------------------------------------------


def add_gait_arguments(parser: argparse.ArgumentParser, *, steps: bool = True) -> None:
    """``(--preset NAME | --gait FILE) [--set KEY=VALUE ...] [--steps N] [--rate HZ]``."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--preset",
        metavar="NAME",
        type=preset_name,
        help=f"a shipped gait: {', '.join(preset_names())} (default: paper)",
    )
    group.add_argument(
        "--gait",
        metavar="FILE",
        type=input_file,
        help="a gait file (TOML) instead of a preset (default: --preset paper)",
    )
    parser.add_argument(
        "--set",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        dest="overrides",
        help="override a gait key, e.g. --set speed=0.1 or --set timing.lift.t_b=2.3; "
        "repeatable (default: no overrides)",
    )
    if steps:
        parser.add_argument(
            "--steps",
            type=gait_value("steps"),
            metavar="N",
            help="steady steps (default: the gait's)",
        )
        parser.add_argument(
            "--rate",
            type=gait_value("rate"),
            metavar="HZ",
            help="frame rate [Hz] (default: the gait's)",
        )


def gait_from_args(args: argparse.Namespace) -> Gait:
    """The gait the arguments name, with ``--set`` overrides (and ``--steps``/``--rate``)."""
    overrides = dict(parse_override(text) for text in args.overrides)
    if getattr(args, "steps", None) is not None:
        overrides["steps"] = args.steps
    if getattr(args, "rate", None) is not None:
        overrides["rate"] = args.rate
    if args.gait is not None:
        return load_gait(args.gait, overrides)
    return load_preset(args.preset or "paper", overrides)


def gait_on_robot(args: argparse.Namespace, gait: Gait, robot: Robot) -> Gait:
    """``gait`` on ``robot`` (docs/method.md §14), with a note and warnings on stderr.

    A preset is scaled to the robot (:func:`~harmonic_gait.robot.scaling.scale_gait`),
    the ``--set`` keys kept; on the laboratory biped that changes nothing but a robot
    file's own ``com_height``. A gait file of the user's is used as written, only checked
    (:func:`~harmonic_gait.robot.scaling.check_gait_on_robot`). What was scaled is one
    ``hgait: ...`` line, each warning one ``hgait: warning: ...`` line.
    """
    from harmonic_gait.robot.scaling import check_gait_on_robot, scale_gait

    if args.gait is not None:
        print_warnings(check_gait_on_robot(gait, robot))
        return gait
    scaled = scale_gait(gait, robot, keep=[parse_override(text)[0] for text in args.overrides])
    if scaled.changes:
        print(f"hgait: {scaled.note()}", file=sys.stderr, flush=True)
    print_warnings(scaled.warnings)
    return scaled.gait


def robot_and_gait(args: argparse.Namespace) -> tuple[Robot, Gait]:
    """The robot ``--robot`` names and the gait of the arguments on it (:func:`gait_on_robot`)."""
    from harmonic_gait.robot.robotfile import load_robot

    robot = load_robot(args.robot)
    return robot, gait_on_robot(args, gait_from_args(args), robot)


def print_warnings(warnings: Sequence[str]) -> None:
    """Each warning as one ``hgait: warning: ...`` line on stderr."""
    for line in warnings:
        print(f"hgait: warning: {line}", file=sys.stderr, flush=True)


def add_robot_argument(parser: argparse.ArgumentParser) -> None:
    """``--robot FILE`` (default: the shipped laboratory biped)."""
    parser.add_argument(
        "--robot",
        metavar="FILE",
        type=input_file,
        help="robot file (TOML) (default: the shipped laboratory biped)",
    )


def add_feedforward_argument(parser: argparse.ArgumentParser, what: str) -> None:
    """``--feedforward on|off`` (docs/method.md §7.10): ``what`` says what it changes;
    unset, the gait file's ``gait.feedforward`` decides (:func:`feedforward_flag`)."""
    parser.add_argument(
        "--feedforward",
        choices=("on", "off"),
        default=None,
        help=f"{what} (docs/method.md §7.10) (default: what the gait file says, "
        "gait.feedforward; off when unset)",
    )


def feedforward_flag(args: argparse.Namespace) -> bool | None:
    """The ``--feedforward`` of :func:`add_feedforward_argument`: ``None`` when unset."""
    return None if args.feedforward is None else args.feedforward == "on"


AUTO = "auto"
"""``--cop-bound auto``: the bound scaled from the gait's sole (:func:`cop_bound_of`)."""


def cop_bound_value(text: str) -> float | str:
    """``--cop-bound``'s value: a length > 0 in [m], or ``auto``."""
    return AUTO if text == AUTO else positive_float(text)


def add_cop_bound_argument(parser: argparse.ArgumentParser, what: str) -> None:
    """``--cop-bound M|auto`` (docs/method.md §7.11): ``what`` says what it plans."""
    parser.add_argument(
        "--cop-bound",
        type=cop_bound_value,
        default=None,
        metavar="M|auto",
        help=f"{what}: the dynamics filter moves the planned CoM so that the planned "
        "motion's centre of pressure (its inverse dynamics) stays within M metres of each "
        "loaded sole's centre, e.g. 0.03; auto: a third of the way to the sole's nearer "
        "edge, from the gait's foot_length and foot_width (docs/method.md §7.11) "
        "(default: the gait's CoM)",
    )


def cop_bound_of(value: float | str | None, gait: Gait) -> float | None:
    """The bound in [m] of a ``--cop-bound`` value for ``gait`` (``None``: no filter)."""
    from harmonic_gait.sim.dynamics_filter import default_cop_bound

    return default_cop_bound(gait) if value == AUTO else value  # type: ignore[return-value]
