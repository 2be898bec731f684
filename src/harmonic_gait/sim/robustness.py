"""How much a walk takes before it falls: pushes, slopes, mass and drive errors (docs/method.md §17).

For each kind of perturbation, the largest value the walk survives is found by bisection
(:func:`bisect_limit`) between a value known to be survived (the nominal walk) and a
bound, each evaluation one simulation of a short walk (``steps`` steady steps, start
and stop included):

- ``push_impulse_Ns``: a push of ``push_duration`` (0.1 s) on the base, forward,
  backward, left and right of the walking direction at that time, centred on the middle
  of single support of the third steady step; its impulse :math:`J = |f|\\,\\Delta t`;
- ``push_impulse_double_support_Ns``: the same centred on the middle of the double
  support that leads into that single support;
- ``slope_deg``: the steepest slope walked up and down;
- ``mass_scale`` and ``drive_scale``: the range of the factor on every body's mass and
  on the drives' :math:`k_p, k_v` that is walked.

**Survived** means the whole short walk runs to its planned end without a fall
(docs/method.md §7.8), i.e. at least the rest of the third step and every step after it
for a push, the whole walk for a model change.

The search scans up from the nominal value with doubling steps to the first failure,
then bisects between the last survived and the first failed value
(:func:`bisect_limit`); so the answer is the limit below which every tried value was
survived, even where survival is not monotone (a large push can be "survived" by the
feet sliding out of the fall that a smaller one causes). A bound that is survived is
reported as the value, flagged ``at_bound``. ``RobustnessSettings.limits`` restricts the
search to some families of :data:`LIMITS` (``hgait robustness --limits push``); the values
of the others are ``null``.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import multiprocessing
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from harmonic_gait.exceptions import ConfigError
from harmonic_gait.gait.frames import INDEX
from harmonic_gait.io import write_text_atomic
from harmonic_gait.sim.capturability import CaptureModel, CaptureState, StepReach
from harmonic_gait.sim.perturbations import Perturbations, Push
from harmonic_gait.sim.robustness_settings import (
    DIRECTIONS,
    LIBRARY,
    LIMITS,
    MODES,
    PARTS,
    PUSHED_STEP,
    RobustnessSettings,
)
from harmonic_gait.sim.simulation import (
    SimOptions,
    SimulationResult,
    Simulator,
    stabilised_options,
)

if TYPE_CHECKING:
    from harmonic_gait.gait.frames import Frames
    from harmonic_gait.gait.gaitfile import Gait
    from harmonic_gait.gait.walk import Walk
    from harmonic_gait.robot.ik import JointTrajectory
    from harmonic_gait.robot.robotfile import Robot


@dataclass(frozen=True)
class Evaluation:
    """One simulated case: the value, whether it was survived, and the fall."""

    value: float
    survived: bool
    fall: str = ""


@dataclass(frozen=True)
class Bisection:
    """Outcome of :func:`bisect_limit`.

    Attributes:
        value: the survived value farthest from the safe one.
        failed: the nearest failed value beyond it (``None``: the bound was survived).
        evaluations: every value tried, in order.
    """

    value: float
    failed: float | None
    evaluations: tuple[Evaluation, ...]

    @property
    def at_bound(self) -> bool:
        """The bound itself was survived (the limit lies beyond it)."""
        return self.failed is None


SCAN_DOUBLINGS = 4
"""The upward scan of :func:`bisect_limit` starts at ``1 / 2**SCAN_DOUBLINGS`` of the
way from the safe value to the bound and doubles its distance from there."""


def bisect_limit(
    evaluate: Callable[[float], Evaluation], safe: float, bound: float, tolerance: float
) -> Bisection:
    """The limit of survival from ``safe`` (survived, not evaluated) towards ``bound``.

    First a scan away from ``safe`` with doubling distance,
    :math:`x_k = s + (b - s)\\,2^{k - K}` for :math:`k = 0 \\ldots K`
    (:data:`SCAN_DOUBLINGS` :math:`= K`; points closer to ``safe`` than ``tolerance``
    are skipped), stops at the first failure (or survives the bound: that is the
    answer). Then the bracket ``[last survived, first failed]`` is
    halved until its width is at most ``tolerance``:

    .. math:: m = (a + b)/2, \\quad (a, b) \\leftarrow (m, b)\\ \\text{if survived, else}\\ (a, m)

    Scanning up from the safe side first means that a large value survived by luck (a
    foot sliding out of a fall) above a smaller one that falls is not taken for the
    limit. ``bound`` may lie on either side of ``safe``.
    """
    if not tolerance > 0:
        raise ConfigError(LIBRARY, "tolerance", tolerance, "> 0")
    tried: list[Evaluation] = []
    good, bad = safe, None
    for k in range(SCAN_DOUBLINGS + 1):
        x = safe + (bound - safe) * 2.0 ** (k - SCAN_DOUBLINGS)
        if abs(x - safe) < tolerance and k < SCAN_DOUBLINGS:
            continue
        tried.append(evaluate(x))
        if not tried[-1].survived:
            bad = x
            break
        good = x
    if bad is None:
        return Bisection(bound, None, tuple(tried))
    while abs(bad - good) > tolerance:
        mid = 0.5 * (good + bad)
        tried.append(evaluate(mid))
        if tried[-1].survived:
            good = mid
        else:
            bad = mid
    return Bisection(good, bad, tuple(tried))


# ---------------------------------------------------------------------------------------
# the cases
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Search:
    """One bisection: ``part``/``key`` of the report, from ``safe`` towards ``bound``."""

    part: str
    key: str
    safe: float
    bound: float
    tolerance: float


def searched_parts(settings: RobustnessSettings) -> tuple[str, ...]:
    """The keys of :data:`PARTS` that ``settings.limits`` searches, in that order."""
    chosen = {part for name in settings.limits for part in LIMITS[name]}
    return tuple(part for part in PARTS if part in chosen)


def searches(settings: RobustnessSettings) -> list[Search]:
    """Every bisection of the report parts ``settings.limits`` asks for, in the order of
    :data:`PARTS`."""
    s = settings
    out = [
        Search(part, d, 0.0, s.impulse_max, s.impulse_tolerance)
        for part in ("push_impulse_Ns", "push_impulse_double_support_Ns")
        for d in DIRECTIONS
    ]
    out += [
        Search("slope_deg", "up", 0.0, s.slope_max, s.slope_tolerance),
        Search("slope_deg", "down", 0.0, s.slope_max, s.slope_tolerance),
    ]
    for part in ("mass_scale", "drive_scale"):
        out += [
            Search(part, "min", 1.0, s.scale_min, s.scale_tolerance),
            Search(part, "max", 1.0, s.scale_max, s.scale_tolerance),
        ]
    wanted = searched_parts(settings)
    return [search for search in out if search.part in wanted]


@dataclass(frozen=True)
class PushTimes:
    """When the third steady step is pushed, and the walking direction then.

    Attributes:
        single_support: middle of its single support in [s].
        double_support: middle of the double support leading into it in [s].
        heading_single, heading_double: walking direction (yaw) at those times [rad].
    """

    single_support: float
    double_support: float
    heading_single: float
    heading_double: float


def push_times(walk: Walk, frames: Frames) -> PushTimes:
    """The push times of :data:`PUSHED_STEP` from the planned frames: single support is
    where the swing foot is more than :data:`~harmonic_gait.gait.frames.LIFT_HEIGHT` above its support.

    Raises:
        ConfigError: the walk has fewer steady steps, or that step never lifts a foot.
    """
    steady = walk.steady
    if len(steady) < PUSHED_STEP:
        raise ConfigError(
            LIBRARY, "steps", len(steady), f">= {PUSHED_STEP} (the pushed steady step)"
        )
    module = steady[PUSHED_STEP - 1]
    t = frames.t
    single = frames.single_support
    inside = (frames.module == module.index) & single
    if not inside.any():
        raise ConfigError(LIBRARY, "gait", module.index, "a steady step that lifts its swing foot")
    first = int(np.flatnonzero(inside)[0])
    # the single-support run that starts at ``first``, and the double support before it
    run_end = (
        first + int(np.argmin(single[first:])) - 1 if not single[first:].all() else len(t) - 1
    )
    before = np.flatnonzero(single[:first])
    ds_start = float(t[before[-1]]) if before.size else float(t[0])
    t_single = 0.5 * (float(t[first]) + float(t[run_end]))
    t_double = 0.5 * (ds_start + float(t[first]))
    heading = frames.heading
    return PushTimes(
        single_support=t_single,
        double_support=t_double,
        heading_single=float(np.interp(t_single, t, heading)),
        heading_double=float(np.interp(t_double, t, heading)),
    )


def direction_vector(direction: str, heading: float) -> tuple[float, float]:
    """Unit vector (x, y) of ``direction`` (:data:`DIRECTIONS`) for walking direction
    ``heading`` [rad]: forward :math:`(\\cos\\psi, \\sin\\psi)`, left
    :math:`(-\\sin\\psi, \\cos\\psi)`."""
    c, s = math.cos(heading), math.sin(heading)
    return {
        "forward": (c, s),
        "backward": (-c, -s),
        "left": (-s, c),
        "right": (s, -c),
    }[direction]


def case_perturbations(
    search: Search, value: float, times: PushTimes, settings: RobustnessSettings
) -> Perturbations:
    """The perturbations of ``search`` at ``value`` (a push centred on its time)."""
    if search.part.startswith("push_impulse"):
        single = search.part == "push_impulse_Ns"
        t_mid = times.single_support if single else times.double_support
        heading = times.heading_single if single else times.heading_double
        ux, uy = direction_vector(search.key, heading)
        force = value / settings.push_duration
        d = settings.push_duration
        return Perturbations(
            pushes=(Push(t=t_mid - 0.5 * d, fx=force * ux, fy=force * uy, duration=d),)
        )
    if search.part == "slope_deg":
        return Perturbations(slope_deg=value if search.key == "up" else -value)
    if search.part == "mass_scale":
        return Perturbations(mass_scale=value)
    return Perturbations(drive_scale=value)


# ---------------------------------------------------------------------------------------
# the capture bound
# ---------------------------------------------------------------------------------------


def capture_problem(
    gait: Gait,
    frames: Frames,
    trajectory: JointTrajectory,
    robot: Robot,
    t: float,
) -> tuple[CaptureModel, CaptureState]:
    """The pendulum of the capture bound (docs/method.md §17.7) for a push that starts
    at ``t`` [s] in single support, from the plan and the robot:

    - :math:`\\omega = \\sqrt{g / z_c}` with the gait's CoM height, the robot's mass, the
      gait's sole (``foot_length``, ``foot_width``);
    - the DCM :math:`c + \\dot c / \\omega` of the planned CoM, the planned swing sole
      and the yaw of its planned landing, in the support sole's frame;
    - the reach (generous on purpose, so that the bound stays an upper bound): a leg
      reaches :math:`r = \\sqrt{l^2 - z_h^2}` horizontally from its hip, with
      :math:`l` the sum of its thigh (hip to knee), shank (knee to ankle) and foot
      (ankle to sole) and
      :math:`z_h` the planned height of the swing hip above the support sole; the soles'
      centres at most :math:`2r` apart along the walk and :math:`y_h + 2r` across it
      (:math:`y_h` the planned lateral distance of the hips), at least the sole width
      across it (no step across or onto the support foot); the swing sole moving at
      most at :math:`v_{max}\\,l` along each axis, the drives' flow limit
      :math:`v_{max}` turning the whole leg.

    Raises:
        ConfigError: ``t`` is not in single support.
    """
    import mujoco

    from harmonic_gait.sim.simulation import simulation_config

    ft = frames.t
    i = int(np.clip(np.searchsorted(ft, t, side="right") - 1, 0, len(ft) - 1))
    if not frames.single_support[i]:
        raise ConfigError(LIBRARY, "t", t, "a time in single support")
    support, swing = frames.support[i], frames.swing_foot[i]
    side = int(frames.swing_side[i])
    landed = np.flatnonzero(~frames.single_support[i:])
    swing_yaw = frames.swing_foot[i + int(landed[0]) if landed.size else -1, 5]
    c, s = math.cos(support[5]), math.sin(support[5])
    to_sole = np.array([[c, s], [-s, c]])
    com = np.array([np.interp(t, ft, frames["com_x"]), np.interp(t, ft, frames["com_y"])])
    idx = [INDEX["com_x"], INDEX["com_y"]]
    vel = np.array([np.interp(t, ft, frames.velocity[:, k]) for k in idx])
    gravity = float(np.linalg.norm(robot.model.opt.gravity))
    omega = math.sqrt(gravity / float(frames.com_z))
    dcm = to_sole @ (com + vel / omega - support[:2])
    swing_xy = to_sole @ (swing[:2] - support[:2])
    # the legs in the planned pose at t
    j = int(np.clip(np.searchsorted(trajectory.t, t, side="right") - 1, 0, len(trajectory.t) - 1))
    d = robot.make_data()
    d.qpos[:] = robot.qpos(
        trajectory.base_position[j], trajectory.base_quaternion[j], trajectory.joints[j]
    )
    mujoco.mj_kinematics(robot.model, d)
    swing_leg = robot.legs["left" if side > 0 else "right"]
    support_leg = robot.legs["right" if side > 0 else "left"]

    def anchor(leg: Any, role: str) -> NDArray[np.float64]:
        return np.asarray(d.xanchor[leg.joint_ids[leg.index(role)]])

    chain = [anchor(swing_leg, role) for role in ("hip_pitch", "knee", "ankle_pitch")]
    chain.append(np.asarray(d.site_xpos[swing_leg.sole_site_id]))
    hip = chain[0]
    length = float(sum(np.linalg.norm(b - a) for a, b in itertools.pairwise(chain)))
    support_sole = np.asarray(d.site_xpos[support_leg.sole_site_id])
    height = float(hip[2] - support_sole[2])
    r = math.sqrt(max(length**2 - height**2, 0.0))
    hips = to_sole @ (hip[:2] - anchor(support_leg, "hip_pitch")[:2])
    sim_cfg = simulation_config(robot)
    half = (0.5 * gait.gait.foot_length, 0.5 * gait.gait.foot_width)
    reach = StepReach(
        forward=2.0 * r,
        inner=gait.gait.foot_width,
        outer=max(abs(float(hips[1])) + 2.0 * r, gait.gait.foot_width),
        speed=sim_cfg.drive.velocity_limit * length,
    )
    model = CaptureModel(omega=omega, mass=robot.total_mass, sole_half=half, reach=reach)
    state = CaptureState(
        dcm=(float(dcm[0]), float(dcm[1])),
        swing=(float(swing_xy[0]), float(swing_xy[1])),
        swing_side=side,
        swing_yaw=float(swing_yaw - support[5]),  # the model reads only its cos and sin
    )
    return model, state


def capture_bounds(
    gait: Gait,
    frames: Frames,
    trajectory: JointTrajectory,
    robot: Robot,
    times: PushTimes,
    settings: RobustnessSettings,
) -> dict[str, dict[str, float]]:
    """The capture bounds [N s] of the single-support push of each direction of
    :data:`DIRECTIONS` (docs/method.md §17.7): the largest push of
    ``settings.push_duration``, centred where the robustness search pushes, that the
    pendulum of :func:`capture_problem` captures with one step
    (``"push_impulse_Ns"``) and with its support sole alone
    (``"push_impulse_no_step_Ns"``), each to :data:`CAPTURE_TOLERANCE` (a search of a
    fraction of a second)."""
    d = settings.push_duration
    t0 = times.single_support - 0.5 * d
    model, state = capture_problem(gait, frames, trajectory, robot, t0)
    sole_only = dataclasses.replace(model, reach=None)
    heading = times.heading_single
    i = int(np.clip(np.searchsorted(frames.t, t0, side="right") - 1, 0, len(frames.t) - 1))
    yaw = float(frames.support[i, 5])
    out: dict[str, dict[str, float]] = {key: {} for key in CAPTURE_KEYS}
    for direction in DIRECTIONS:
        u = direction_vector(direction, heading - yaw)  # in the support sole frame
        for key, m in zip(CAPTURE_KEYS, (model, sole_only), strict=True):
            out[key][direction] = m.limit(
                state, u, d, upper=CAPTURE_UPPER, tolerance=CAPTURE_TOLERANCE
            )
    return out


CAPTURE_KEYS = ("push_impulse_Ns", "push_impulse_no_step_Ns")
"""The keys of ``capture_bound`` in ``robustness.json``: the bound with one step and the
bound of the support sole alone."""

CAPTURE_UPPER = 2000.0
"""The largest capture bound searched in [N s]."""

CAPTURE_TOLERANCE = 0.01
"""Bisection tolerance of the capture bound in [N s]: small against a light robot's pushes
(G1's are a few N s), and the search still takes a fraction of a second."""


# ---------------------------------------------------------------------------------------
# running them
# ---------------------------------------------------------------------------------------


@dataclass
class _Case:
    """What a worker process needs to simulate a case: the planned walk, its IK."""

    walk: Walk
    frames: Frames
    trajectory: JointTrajectory
    robot: Any
    times: PushTimes
    settings: RobustnessSettings
    simulators: dict[Perturbations, Simulator] = field(default_factory=dict)

    @property
    def feedforward(self) -> bool:
        """The compliance feedforward: the settings', else the gait's (docs/method.md §7.10)."""
        if self.settings.feedforward is not None:
            return self.settings.feedforward
        return bool(self.walk.gait.gait.feedforward)

    def run(
        self, mode: str, perturbations: Perturbations, *, log: bool = False
    ) -> SimulationResult:
        """One short walk with ``perturbations`` in ``mode``; with ``log``, the
        stabiliser's log recorded (docs/method.md §16.10)."""
        model = perturbations.model_part()
        sim = self.simulators.get(model)
        if sim is None:
            sim = Simulator(self.robot, perturbations=model)
            if not model.changes_model:  # the nominal scene serves every push
                self.simulators[model] = sim
        options = mode_options(mode, perturbations, self.robot, feedforward=self.feedforward)
        return sim.run(
            self.trajectory,
            frames=self.frames,
            walk=self.walk,
            options=dataclasses.replace(options, stabiliser_log=log),
            gait_name=self.walk.gait.gait.name,
        )

    def simulate(self, mode: str, perturbations: Perturbations) -> Evaluation:
        """One short walk with ``perturbations`` in ``mode``: survived or the fall."""
        result = self.run(mode, perturbations)
        return Evaluation(0.0, not result.fell, str(result.fall) if result.fall else "")


def mode_options(
    mode: str, perturbations: Perturbations, robot: Robot, *, feedforward: bool = False
) -> SimOptions:
    """The run options of ``mode`` (:data:`MODES`): open loop, or the robot file's
    ``[stabiliser]`` in the loop with exact sensors (docs/method.md §16); either with the
    compliance feedforward when ``feedforward`` (§7.10).

    Raises:
        ConfigError: an unknown mode, or an invalid ``[stabiliser]`` table.
    """
    if mode not in MODES:
        raise ConfigError(LIBRARY, "mode", mode, f"one of {MODES}")
    return stabilised_options(
        robot,
        stabiliser=mode == "stabilised",
        perturbations=perturbations,
        feedforward=feedforward,
        stabiliser_log=False,  # a search reads only whether the walk fell
    )


_WORKER: _Case | None = None


def _prepare(gait: Gait, robot_file: str | None, settings: RobustnessSettings) -> _Case:
    from harmonic_gait.robot.robotfile import load_robot
    from harmonic_gait.sim.simulation import plan_trajectory

    robot = load_robot(robot_file)
    nominal = Simulator(robot)
    planned = plan_trajectory(
        gait,
        robot,
        steps=settings.steps,
        cop_bound=settings.cop_bound,
        model=nominal.nominal_model,
    )
    walk, frames = planned.walk, planned.frames
    case = _Case(walk, frames, planned.trajectory, robot, push_times(walk, frames), settings)
    case.simulators[Perturbations()] = nominal
    return case


def _init_worker(gait: Gait, robot_file: str | None, settings: RobustnessSettings) -> None:
    global _WORKER
    _WORKER = _prepare(gait, robot_file, settings)


def _run_search(mode: str, search: Search) -> tuple[str, Search, Bisection]:
    """In a worker: one bisection of ``search`` in ``mode``."""
    case = _WORKER
    if case is None:  # pragma: no cover - the pool initialiser always ran
        raise RuntimeError("robustness worker not initialised")

    def evaluate(value: float) -> Evaluation:
        p = case_perturbations(search, value, case.times, case.settings)
        e = case.simulate(mode, p)
        return Evaluation(value, e.survived, e.fall)

    return mode, search, bisect_limit(evaluate, search.safe, search.bound, search.tolerance)


@dataclass
class RobustnessReport:
    """The measured limits of a walk (docs/method.md §17).

    Attributes:
        parts: per mode of :data:`MODES`, per key of :data:`PARTS`, per sub-key, the
            bisection; a mode that was not run maps to ``None``.
        nominal: per mode run, the unperturbed short walk.
        missing: per mode not run, why.
        settings: the bounds and tolerances.
        times: when the pushes were applied.
        gait, robot: names; ``wall_time``: seconds of the whole search.
        feedforward: both modes commanded the drives with the compliance feedforward.
        capture_bound: per key of :data:`CAPTURE_KEYS` (one step, no step), per direction
            of :data:`DIRECTIONS`, the capture bound of the single-support push in [N s]
            (:func:`capture_bounds`, docs/method.md §17.7); ``None`` when the pushes were
            not searched.
    """

    parts: dict[str, dict[str, dict[str, Bisection]] | None]
    nominal: dict[str, Evaluation]
    missing: dict[str, str]
    settings: RobustnessSettings
    times: PushTimes
    gait: str
    robot: str
    wall_time: float = 0.0
    feedforward: bool = False
    capture_bound: dict[str, dict[str, float]] | None = None

    def as_json(self) -> dict[str, Any]:
        """``robustness.json``: ``{"open_loop": {...}, "stabilised": {...},
        "capture_bound": {...}}``, each mode's part with the keys of :data:`PARTS`
        (``null`` for a mode not run, and for every value of a mode whose nominal walk
        fell); ``capture_bound`` is ``{"push_impulse_Ns": {direction: N s},
        "push_impulse_no_step_Ns": {...}}``, the pendulum's bounds on the single-support
        pushes with one step and without (``null`` when the pushes were not searched)."""
        out: dict[str, Any] = {}
        for mode in MODES:
            part = self.parts.get(mode)
            if part is None:
                out[mode] = None
                continue
            out[mode] = {
                key: {sub: _value(part, key, sub) for sub in subs} for key, subs in PARTS.items()
            }
        bound = self.capture_bound
        out["capture_bound"] = (
            None
            if bound is None
            else {key: {d: float(bound[key][d]) for d in DIRECTIONS} for key in CAPTURE_KEYS}
        )
        return out

    def cases(self) -> dict[str, Any]:
        """Every simulated case (``robustness_cases.json``): settings, push times, the
        nominal walks and each bisection's evaluations."""
        evaluations: dict[str, Any] = {}
        for mode, part in self.parts.items():
            if part is None:
                continue
            evaluations[mode] = {
                key: {
                    sub: {
                        "value": b.value,
                        "failed": b.failed,
                        "at_bound": b.at_bound,
                        "evaluations": [asdict(e) for e in b.evaluations],
                    }
                    for sub, b in subs.items()
                }
                for key, subs in part.items()
            }
        return {
            "gait": self.gait,
            "robot": self.robot,
            "settings": asdict(self.settings),
            "feedforward": self.feedforward,
            "push_times_s": asdict(self.times),
            "nominal": {m: asdict(e) for m, e in self.nominal.items()},
            "missing": dict(self.missing),
            "wall_time_s": self.wall_time,
            "searches": evaluations,
        }

    def markdown(self) -> str:
        """``robustness.md``: the table of limits, open loop against stabilised."""
        s = self.settings
        lines = [
            f"# Robustness: gait '{self.gait}' on {self.robot}",
            "",
            f"Short walk of {s.steps} steady steps (start and stop included). Survived: the "
            "walk runs to its planned end without a fall (docs/method.md §7.8, §17). Pushes of "
            f"{s.push_duration:g} s on the base, centred on the middle of single support of "
            f"steady step {PUSHED_STEP} (t = {self.times.single_support:.2f} s) or of the "
            f"double support before it (t = {self.times.double_support:.2f} s). "
            f"Bisection bounds and tolerances: impulse {s.impulse_max:g} ± "
            f"{s.impulse_tolerance:g} N s, slope {s.slope_max:g} ± {s.slope_tolerance:g} deg, "
            f"factors {s.scale_min:g}…{s.scale_max:g} ± {s.scale_tolerance:g}; "
            "'≥' marks a bound that was survived. "
            + (
                "Both modes command the drives with the compliance feedforward "
                "(docs/method.md §7.10). "
                if self.feedforward
                else ""
            )
            + (
                f"Both modes walk the plan of the dynamics filter, CoP bound "
                f"{1000 * s.cop_bound:g} mm (docs/method.md §7.11). "
                if s.cop_bound is not None
                else ""
            )
            + f"Wall time {self.wall_time:.0f} s.",
            "",
            "| limit | " + " | ".join(MODES) + " |",
            "|---|" + "---|" * len(MODES),
        ]
        wanted = searched_parts(s)
        for key, subs in PARTS.items():
            searched = key in wanted
            for sub in subs:
                cells = []
                for mode in MODES:
                    part = self.parts.get(mode)
                    cells.append(
                        _cell(part, key, sub, self.nominal.get(mode))
                        if searched or part is None
                        else "not searched"
                    )
                lines.append(f"| {key} {sub} | " + " | ".join(cells) + " |")
        lines.append("")
        if self.capture_bound is not None:
            step, sole = (self.capture_bound[key] for key in CAPTURE_KEYS)
            lines += [
                "The pendulum's capture bounds on the single-support pushes (the robot's "
                "soles and reach, no angular momentum; docs/method.md §17.7): with one step, "
                "and with the support sole alone; each mode's limit, and its share of each:",
                "",
                "| push, single support | bound, one step [N s] | bound, no step [N s] | "
                + " | ".join(MODES)
                + " |",
                "|---|---|---|" + "---|" * len(MODES),
            ]
            for d in DIRECTIONS:
                cells = []
                for mode in MODES:
                    got = _value(self.parts.get(mode) or {}, "push_impulse_Ns", d)
                    cells.append(
                        "n/a"
                        if got is None
                        else f"{got:.3g} ({_share(got, step[d])} / {_share(got, sole[d])})"
                    )
                lines.append(
                    f"| {d} | {step[d]:.3g} | {sole[d]:.3g} | " + " | ".join(cells) + " |"
                )
            lines.append("")
        if len(wanted) < len(PARTS):
            lines.append(
                f"- limits searched: {', '.join(s.limits)} (`--limits`); the others are "
                "`null` in robustness.json."
            )
        for mode, reason in self.missing.items():
            lines.append(f"- {mode}: not run ({reason}).")
        for mode, e in self.nominal.items():
            if not e.survived:
                lines.append(f"- {mode}: the unperturbed walk already falls: {e.fall}.")
        return "\n".join(lines) + "\n"

    def save(self, out: str | Path) -> list[Path]:
        """Write ``robustness.json``, ``robustness_cases.json`` and ``robustness.md``
        into ``out`` (each whole or not at all); the figure is
        :func:`harmonic_gait.viz.sim_plots.plot_robustness`."""
        out = Path(out)
        return [
            write_text_atomic(out / "robustness.json", json.dumps(self.as_json(), indent=2)),
            write_text_atomic(out / "robustness_cases.json", json.dumps(self.cases(), indent=2)),
            write_text_atomic(out / "robustness.md", self.markdown()),
        ]


def _share(value: float, bound: float) -> str:
    return "n/a" if bound <= 0.0 else f"{value / bound:.0%}"


def _value(part: dict[str, dict[str, Bisection]], key: str, sub: str) -> float | None:
    b = part.get(key, {}).get(sub)
    return None if b is None else float(b.value)


def _cell(
    part: dict[str, dict[str, Bisection]] | None, key: str, sub: str, nominal: Evaluation | None
) -> str:
    if part is None:
        return "not run"
    b = part.get(key, {}).get(sub)
    if b is None:
        return "n/a (the nominal walk falls)" if nominal and not nominal.survived else "n/a"
    return f"{'≥ ' if b.at_bound else ''}{b.value:.3g}"


def robustness(
    gait: Gait,
    robot_file: str | Path | None = None,
    *,
    settings: RobustnessSettings | None = None,
    jobs: int = 1,
    modes: tuple[str, ...] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> RobustnessReport:
    """Bisect every limit of :data:`PARTS` that ``settings.limits`` asks for, for each
    mode (docs/method.md §17).

    Args:
        gait: the validated gait (its ``steps`` are replaced by ``settings.steps``).
        robot_file: robot file (``None``: the laboratory biped).
        settings: bounds and tolerances.
        jobs: worker processes (each runs whole bisections; 1: in this process).
        modes: the modes to run (default: :data:`MODES`, open loop and stabilised).
        progress: called with ``(searches done, searches in all)``.

    Raises:
        ConfigError: ``jobs`` < 1, an unknown mode, a walk too short to push its third
            step, or settings out of range.
        UnreachablePoseError: IK cannot reach a frame of the walk.
    """
    import time

    settings = settings or RobustnessSettings()
    if jobs < 1:
        raise ConfigError(LIBRARY, "jobs", jobs, ">= 1 worker process")
    run_modes = MODES if modes is None else modes
    for mode in run_modes:
        if mode not in MODES:
            raise ConfigError(LIBRARY, "mode", mode, f"one of {MODES}")
    t0 = time.perf_counter()
    robot_text = None if robot_file is None else str(robot_file)
    main = _prepare(gait, robot_text, settings)
    todo = [(mode, s) for mode in run_modes for s in searches(settings)]
    parts: dict[str, dict[str, dict[str, Bisection]] | None] = {
        mode: ({} if mode in run_modes else None) for mode in MODES
    }
    nominal = {mode: main.simulate(mode, Perturbations()) for mode in run_modes}
    todo = [(mode, s) for mode, s in todo if nominal[mode].survived]
    for mode, search, bisection in _map_searches(
        todo, jobs, gait, robot_text, settings, main, progress
    ):
        part = parts[mode]
        if part is not None:
            part.setdefault(search.part, {})[search.key] = bisection
    missing = {mode: "not asked for" for mode in MODES if mode not in run_modes}
    capture = (
        capture_bounds(gait, main.frames, main.trajectory, main.robot, main.times, settings)
        if "push_impulse_Ns" in searched_parts(settings)
        else None
    )
    return RobustnessReport(
        parts=parts,
        nominal=nominal,
        missing=missing,
        settings=settings,
        times=main.times,
        gait=gait.gait.name,
        robot=main.robot.name,
        wall_time=time.perf_counter() - t0,
        feedforward=main.feedforward,
        capture_bound=capture,
    )


@dataclass(frozen=True)
class Fall:
    """The first failed value of one search, simulated again (:func:`replay_falls`).

    Attributes:
        mode: the mode (:data:`MODES`).
        search: the search.
        value: its first value that fell (in the search's unit).
        result: the walk at that value, with the stabiliser's log in closed loop.
    """

    mode: str
    search: Search
    value: float
    result: SimulationResult

    @property
    def name(self) -> str:
        """``<mode>/<part>-<key>``: where ``hgait robustness --falls`` writes it."""
        return f"{self.mode}/{self.search.part}-{self.search.key}"


def replay_falls(
    gait: Gait, robot_file: str | Path | None, report: RobustnessReport
) -> Iterator[Fall]:
    """Each search of ``report`` that found a fall, simulated again at its first failed
    value, in report order, with the stabiliser's log in closed loop (docs/method.md
    §16.10, §17.5): the walks to read why the limit is where it is. Every simulation is
    repeatable, so each replay falls as its search's evaluation did.

    Args:
        gait: the gait of the report.
        robot_file: its robot file (``None``: the laboratory biped).
        report: the report, with its settings.
    """
    settings = report.settings
    case = _prepare(gait, None if robot_file is None else str(robot_file), settings)
    for mode in MODES:
        part = report.parts.get(mode)
        if part is None:
            continue
        for search in searches(settings):
            bisection = part.get(search.part, {}).get(search.key)
            if bisection is None or bisection.failed is None:
                continue
            p = case_perturbations(search, bisection.failed, case.times, settings)
            result = case.run(mode, p, log=mode == "stabilised")
            yield Fall(mode, search, float(bisection.failed), result)


def _map_searches(
    todo: list[tuple[str, Search]],
    jobs: int,
    gait: Gait,
    robot_file: str | None,
    settings: RobustnessSettings,
    main: _Case,
    progress: Callable[[int, int], None] | None,
) -> Iterator[tuple[str, Search, Bisection]]:
    """Run the bisections in this process (``jobs`` 1) or in ``jobs`` spawned workers,
    yielding each as it finishes."""
    global _WORKER
    total = len(todo)
    if jobs == 1 or total <= 1:
        _WORKER = main
        try:
            for done, (mode, search) in enumerate(todo, start=1):
                yield _run_search(mode, search)
                if progress is not None:
                    progress(done, total)
        finally:
            _WORKER = None
        return
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        max_workers=min(jobs, total),
        mp_context=ctx,
        initializer=_init_worker,
        initargs=(gait, robot_file, settings),
    ) as pool:
        futures = [pool.submit(_run_search, mode, search) for mode, search in todo]
        for done, future in enumerate(as_completed(futures), start=1):
            yield future.result()
            if progress is not None:
                progress(done, total)


__all__ = [
    "CAPTURE_KEYS",
    "CAPTURE_TOLERANCE",
    "CAPTURE_UPPER",
    "DIRECTIONS",
    "LIMITS",
    "MODES",
    "PARTS",
    "PUSHED_STEP",
    "SCAN_DOUBLINGS",
    "Bisection",
    "Evaluation",
    "Fall",
    "PushTimes",
    "RobustnessReport",
    "RobustnessSettings",
    "Search",
    "bisect_limit",
    "capture_bounds",
    "capture_problem",
    "case_perturbations",
    "direction_vector",
    "mode_options",
    "push_times",
    "replay_falls",
    "robustness",
    "searched_parts",
    "searches",
]
