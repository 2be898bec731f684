"""Measured characteristics of a walk: the figures of the paper's Table 1 (docs/method.md §4).

Every figure is *measured from the frames* (not read back from the parameters), over the
steady modules of the walk, so that ``hgait info`` checks the generator end to end.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from harmonic_gait.gait.pose import INDEX
from harmonic_gait.gait.walk import Module, Walk


@dataclass(frozen=True)
class Characteristics:
    """Table-1 figures of a walk (docs/method.md §4).

    Attributes:
        mean_speed: CoM advance along the walk over the steady modules divided by their
            duration, [m/s].
        lift_height: highest swing-foot lift above the support sole, [m].
        step_length: mean distance between successive footholds along the walk, [m].
        foot_spacing: mean lateral distance between the sole centres in double support, [m].
        com_shift: mean peak-to-peak CoM lateral excursion per steady module, [m].
        body_tilt: largest extra frontal-plane body tilt ``|body_roll|``, [rad].
        distance: CoM advance along the walk over all modules, [m].
        duration: duration of the whole walk, [s].
    """

    mean_speed: float
    lift_height: float
    step_length: float
    foot_spacing: float
    com_shift: float
    body_tilt: float
    distance: float
    duration: float

    def as_dict(self) -> dict[str, float]:
        """Plain dict of the figures."""
        return asdict(self)


def measure(walk: Walk, rate: float = 1000.0) -> Characteristics:
    """Measure a walk's Table-1 figures from frames sampled at ``rate`` [Hz].

    Over the steady modules (the whole walk if it has none): the CoM advance along
    each module's heading divided by the time gives the mean speed; the landings give step length and spacing
    (projected on each module's heading); the CoM lateral coordinate in each module's
    frame gives the shift.
    """
    frames = walk.frames(rate)
    modules = walk.steady or walk.modules
    first, last = modules[0], modules[-1]
    in_steady = (frames.module >= first.index) & (frames.module <= last.index)
    steady = frames.slice(in_steady)

    elapsed = sum(m.duration for m in modules)
    mean_speed = sum(_advance(m) for m in modules) / elapsed if elapsed > 0 else 0.0

    lift = float(np.max(steady["swing_z"] - steady.support[:, 2]))

    steps, spacing, shift = [], [], []
    prev_landing = walk.modules[first.index - 1].landing if first.index > 0 else None
    for m in modules:
        c, s = np.cos(m.heading), np.sin(m.heading)
        if prev_landing is not None:
            d = np.array([m.landing.x - prev_landing.x, m.landing.y - prev_landing.y])
            steps.append(float(abs(d @ np.array([c, s]))))
        rel = np.array([m.landing.x - m.support.x, m.landing.y - m.support.y])
        spacing.append(float(abs(rel @ np.array([-s, c]))))
        sel = steady.module == m.index
        lateral = -s * steady["com_x"][sel] + c * steady["com_y"][sel]
        shift.append(float(lateral.max() - lateral.min()))
        prev_landing = m.landing

    distance = sum(_advance(m) for m in walk.modules)
    return Characteristics(
        mean_speed=mean_speed,
        lift_height=lift,
        step_length=float(np.mean(steps)) if steps else 0.0,
        foot_spacing=float(np.mean(spacing)),
        com_shift=float(np.mean(shift)),
        body_tilt=float(np.max(np.abs(frames["body_roll"]))),
        distance=distance,
        duration=walk.duration,
    )


def _advance(m: Module) -> float:
    """CoM advance along the module heading over one module, [m]."""
    dx = m.com_end[0] - m.start[INDEX["com_x"]]
    dy = m.com_end[1] - m.start[INDEX["com_y"]]
    return float(dx * np.cos(m.heading) + dy * np.sin(m.heading))


def requested(walk: Walk) -> dict[str, float]:
    """The values the gait asks for, keyed like :class:`Characteristics`."""
    p = walk.gait.gait
    return {
        "mean_speed": p.speed,
        "lift_height": p.lift_height,
        "step_length": p.step_length,
        "foot_spacing": p.foot_spacing,
        "com_shift": p.com_shift,
        "body_tilt": abs(p.body_tilt),
    }


UNITS = {
    "mean_speed": "m/s",
    "lift_height": "m",
    "step_length": "m",
    "foot_spacing": "m",
    "com_shift": "m",
    "body_tilt": "rad",
    "distance": "m",
    "duration": "s",
}


def format_table(measured: Characteristics, wanted: dict[str, float]) -> str:
    """A text table: figure, requested, measured, relative error."""
    lines = [f"{'figure':<14}{'requested':>12}{'measured':>12}{'error':>9}  unit"]
    for key, value in measured.as_dict().items():
        want = wanted.get(key)
        if want is None:
            lines.append(f"{key:<14}{'':>12}{value:>12.5g}{'':>9}  {UNITS[key]}")
            continue
        err = (value - want) / want * 100 if want else 0.0
        lines.append(f"{key:<14}{want:>12.5g}{value:>12.5g}{err:>8.2f}%  {UNITS[key]}")
    return "\n".join(lines)
