"""Gait optimisation against the foot moments (docs/method.md §8).

A study (:mod:`harmonic_gait.tune.study`) names a starting gait, the parameters that vary and
the criterion. :func:`optimise` minimises the criterion with Optuna:

- **Sampler.** CMA-ES (``optuna.samplers.CmaEsSampler``) started at the starting gait
  (``x0``), or TPE, random, quasi-Monte-Carlo or GP.
- **Objective.** A pluggable function ``(gait, study) -> Evaluation``
  (:mod:`harmonic_gait.tune.objective`, re-exported here). The default,
  :func:`simulation_objective`, simulates the walk on the detailed model
  (:mod:`harmonic_gait.sim.simulation`) and measures the horizontal foot moment
  :math:`|M_h| = \\sqrt{M_x^2 + M_y^2}` of each foot in contact; :func:`zmp_objective`
  is a cheap cart-table estimate of the same quantity on the planned walk.
- **Infeasible trials.** A fall, a ZMP that leaves the support sole (a negative minimum
  ZMP margin: the foot was tipping), a frame IK cannot reach, or a gait the generator
  refuses is not a number: the trial is *pruned*, with the cause in its ``cause`` user
  attribute (docs/method.md §8).
  CMA-ES ignores pruned trials (it resamples, the classic resampling constraint
  handling); TPE ranks them below every feasible trial.
- **Before and after in one study.** The starting gait is enqueued as the first trial
  (user attribute ``role = "start"``).
- **Nothing lost.** Every trial is stored as it finishes in an Optuna RDB storage
  (SQLite by default, PostgreSQL for several machines). Workers are separate processes
  (``multiprocessing`` spawn context) each running ``study.optimize`` on the same
  storage. Running trials carry a heartbeat; a trial whose process died (``kill -9``,
  power loss) is marked failed at once when the process is known dead on this host, or
  by Optuna's heartbeat after the grace period elsewhere. The budget counts *finished*
  trials (complete or pruned), so a restarted run neither redoes nor overshoots it.

The budget is kept exactly across workers: a worker starts a trial only while
``finished + running < budget``, and a trial that finds, once numbered, that the trials
numbered before it already fill the budget ends at once as ``FAIL`` with cause
``surplus`` (not evaluated, not counted).
"""

from __future__ import annotations

import contextlib
import csv
import ctypes
import dataclasses
import datetime
import hashlib
import importlib
import io
import json
import math
import multiprocessing
import os
import signal
import socket
import sys
import textwrap
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import optuna
import sqlalchemy.exc
from optuna.distributions import BaseDistribution, FloatDistribution
from optuna.trial import FrozenTrial, TrialState

from harmonic_gait.exceptions import ConfigError, HarmonicGaitError
from harmonic_gait.gait.gaitfile import Gait
from harmonic_gait.io import check_output_folder, write_text_atomic
from harmonic_gait.tune.objective import (
    BUILTIN,
    MEASURED,
    METRIC_KEYS,
    CriterionError,
    Evaluation,
    Objective,
    check_criterion,
    criterion_metrics,
    criterion_value,
    evaluate,
    resolve_objective,
    simulation_evaluation,
    simulation_metrics,
    simulation_objective,
    simulation_series,
    zmp_objective,
)
from harmonic_gait.tune.study import StudySpec

if TYPE_CHECKING:
    from numpy.typing import NDArray


FINISHED_STATES: tuple[TrialState, ...] = (TrialState.COMPLETE, TrialState.PRUNED)
"""Trial states the budget counts: evaluated, feasible or not."""

# ---------------------------------------------------------------------------------------
# storage, sampler, study
# ---------------------------------------------------------------------------------------


def default_storage(out: str | Path) -> str:
    """``sqlite:///OUT/study.db`` (absolute path)."""
    return f"sqlite:///{(Path(out) / 'study.db').resolve()}"


def make_storage(url: str, *, heartbeat: int = 10) -> optuna.storages.RDBStorage:
    """An Optuna RDB storage with trial heartbeats.

    Args:
        url: SQLAlchemy URL: ``sqlite:///path.db`` or
            ``postgresql+psycopg2://user:password@host:port/db``.
        heartbeat: heartbeat interval in [s]; a running trial without a heartbeat for
            ``3 * heartbeat`` seconds is failed by the next worker that looks.

    Raises:
        ConfigError: the URL is not an RDB URL or the database cannot be reached.
    """
    check_storage_url(url)
    if url.startswith("sqlite:"):
        db = sqlite_path(url)
        if db is not None:
            db.parent.mkdir(parents=True, exist_ok=True)
        engine_kwargs: dict[str, Any] = {"connect_args": {"timeout": 120}}
    else:
        engine_kwargs = {"pool_pre_ping": True}
    try:
        return _open_rdb_storage(url, engine_kwargs, heartbeat)
    except ImportError as exc:
        raise ConfigError(
            "--storage",
            "storage",
            redact_url(url),
            f"database driver missing: {exc} (pip install 'harmonic-gait[postgres]')",
        ) from None
    except sqlalchemy.exc.SQLAlchemyError as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(
            "--storage", "storage", redact_url(url), f"cannot open the storage: {msg}"
        ) from None


def check_storage_url(url: str) -> None:
    """Refuse a storage URL that is not an RDB URL (before anything is created).

    Raises:
        ConfigError: on ``--storage``, naming the accepted forms.
    """
    if not url.startswith(("sqlite:", "postgresql", "mysql")):
        raise ConfigError(
            "--storage",
            "storage",
            url,
            "an RDB URL: sqlite:///study.db or postgresql+psycopg2://...",
        )


def sqlite_path(url: str) -> Path | None:
    """The database file of a ``sqlite:///`` URL (``None`` for another URL or in memory)."""
    if not url.startswith("sqlite:"):
        return None
    db = url.split(":///", 1)[-1]
    return Path(db) if db and db != ":memory:" else None


def _open_rdb_storage(
    url: str, engine_kwargs: dict[str, Any], heartbeat: int, *, attempts: int = 5
) -> optuna.storages.RDBStorage:
    """``RDBStorage(url)``, retried while another process is creating the same tables.

    Two processes creating the tables of a new database at once: the loser gets an
    ``IntegrityError`` (the version row, or PostgreSQL's catalogue entry of a table
    type), on PostgreSQL a ``ProgrammingError`` (``DuplicateTable``: relation already
    exists) or on SQLite an ``OperationalError`` (database locked); the tables exist once
    the winner commits. The last attempt's error propagates.
    """

    def attempt() -> optuna.storages.RDBStorage:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.storages.RDBStorage(
                url,
                engine_kwargs=engine_kwargs,
                heartbeat_interval=heartbeat,
                grace_period=3 * heartbeat,
            )

    for n in range(attempts - 1):
        try:
            return attempt()
        except (
            sqlalchemy.exc.IntegrityError,
            sqlalchemy.exc.OperationalError,
            sqlalchemy.exc.ProgrammingError,
        ):
            time.sleep(0.2 * (n + 1))
    return attempt()


def redact_url(url: str) -> str:
    """The URL with its password hidden."""
    if "@" in url and "://" in url:
        scheme, rest = url.split("://", 1)
        cred, host = rest.rsplit("@", 1)
        user = cred.split(":", 1)[0]
        return f"{scheme}://{user}:***@{host}"
    return url


def _require_sampler_package(study: StudySpec, package: str, allowed: str) -> None:
    """Import ``package`` (an optional dependency of the study's sampler).

    Raises:
        ConfigError: on ``study.sampler``, with ``allowed``, when it cannot be imported.
    """
    try:
        importlib.import_module(package)
    except ImportError:
        raise ConfigError(study.source, "study.sampler", study.sampler, allowed) from None


class FixedSpaceCmaEsSampler(optuna.samplers.CmaEsSampler):
    """Optuna's CMA-ES over a search space given up front, started at ``x0``.

    :class:`optuna.samplers.CmaEsSampler` infers its search space from the *completed*
    trials. While none has completed, it samples every parameter independently and
    uniformly over its whole range: with a starting gait that is infeasible (a pruned first
    trial, docs/method.md §8.6), the "search around the start" was a random search of the
    whole box, and most of its trials fell. Here the space is the study's own from the
    first trial on, so every trial after the enqueued start is drawn from the CMA-ES
    distribution around ``x0``, and a pruned trial is resampled from the same generation
    (it never enters a generation's ranking).

    When the starting trial completes, the trials drawn are the parent class's, the same
    seed giving the same points.

    Args:
        space: parameter name -> distribution (float or int; single-valued ones are left
            to the trial, as in the parent).
        **kwargs: :class:`~optuna.samplers.CmaEsSampler`'s (``x0``, ``sigma0``, ``seed``).
    """

    def __init__(self, space: Mapping[str, BaseDistribution], **kwargs: Any) -> None:
        kwargs.setdefault("warn_independent_sampling", False)
        super().__init__(n_startup_trials=0, **kwargs)
        # the parent's IntersectionSearchSpace sorts by name: the same order here
        self._fixed_space = {
            name: space[name] for name in sorted(space) if not space[name].single()
        }

    def infer_relative_search_space(
        self, study: optuna.Study, trial: optuna.trial.FrozenTrial
    ) -> dict[str, BaseDistribution]:
        return dict(self._fixed_space)

    def sample_relative(
        self,
        study: optuna.Study,
        trial: optuna.trial.FrozenTrial,
        search_space: dict[str, BaseDistribution],
    ) -> dict[str, Any]:
        if "fixed_params" in trial.system_attrs:
            return {}  # an enqueued trial (the start): its values are given, draw nothing
        return super().sample_relative(study, trial, search_space)


def make_sampler(study: StudySpec, *, seed: int | None = None) -> optuna.samplers.BaseSampler:
    """The study's sampler; CMA-ES starts at the starting gait.

    Args:
        study: the study.
        seed: sampler seed (default ``study.seed``); workers pass distinct seeds so that
            they do not draw the same points (QMC keeps the study seed: its sequence is
            shared by all workers through the storage).

    Raises:
        ConfigError: ``gp`` without PyTorch installed.
    """
    seed = study.seed if seed is None else seed
    name = study.sampler
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        warnings.simplefilter("ignore", FutureWarning)
        if name == "cmaes":
            _require_sampler_package(study, "cmaes", "needs the cmaes package (pip install cmaes)")
            space = {
                p.path: FloatDistribution(p.low, p.high, log=p.log, step=p.step)
                for p in study.parameters
            }
            return FixedSpaceCmaEsSampler(space, x0=study.x0, sigma0=study.sigma0, seed=seed)
        if name == "tpe":
            return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True)
        if name == "random":
            return optuna.samplers.RandomSampler(seed=seed)
        if name == "qmc":
            return optuna.samplers.QMCSampler(
                seed=study.seed, scramble=True, warn_asynchronous_seeding=False
            )
        if name == "gp":
            _require_sampler_package(
                study, "torch", "needs PyTorch (pip install torch); or use cmaes, tpe, random, qmc"
            )
            return optuna.samplers.GPSampler(seed=seed)
    raise ConfigError(study.source, "study.sampler", name, "one of cmaes, tpe, random, qmc, gp")


def study_fingerprint(study: StudySpec) -> dict[str, Any]:
    """What must not change between the runs of one stored study (not the budget)."""
    robot = None
    if study.robot is not None:
        robot = hashlib.sha256(Path(study.robot).read_bytes()).hexdigest()[:16]
    return {
        "start": study.start.to_dict(),
        "robot": robot,
        "steps": study.steps,
        "objective": study.objective,
        "criterion": dataclasses.asdict(study.criterion),
        "parameters": [
            {"path": p.path, "low": p.low, "high": p.high, "log": p.log, "step": p.step}
            for p in study.parameters
        ],
        # only when set, so that studies stored before these options still resume
        **({"stabiliser": True} if study.stabiliser else {}),
        **({"feedforward": True} if study.feedforward else {}),
    }


def open_study(study: StudySpec, storage: str | optuna.storages.BaseStorage) -> optuna.Study:
    """Create the study in ``storage``, or load it if it exists (same study file).

    Enqueues the starting gait as a trial (``role = "start"``) unless one is already
    finished, running or waiting.

    Raises:
        ConfigError: a study of that name exists in the storage with another search
            space, starting gait, criterion or objective.
    """
    if isinstance(storage, str):
        storage = make_storage(storage, heartbeat=study.heartbeat)
    opt = optuna.create_study(
        storage=storage,
        study_name=study.name,
        direction="minimize",
        load_if_exists=True,
        sampler=make_sampler(study),
    )
    fp = json.loads(json.dumps(study_fingerprint(study)))
    stored = opt.user_attrs.get("fingerprint")
    if stored is None:
        opt.set_user_attr("fingerprint", fp)
        opt.set_user_attr("source", study.source)
    elif stored != fp:
        diff = [k for k in fp if fp[k] != stored.get(k)]
        raise ConfigError(
            study.source,
            "study.name",
            study.name,
            f"a study of this name in the storage was made from a different study "
            f"(differs in: {', '.join(diff)}); rename the study or use another storage",
        )
    active = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING, TrialState.WAITING)
    if not any(
        t.user_attrs.get("role") == "start" for t in opt.get_trials(deepcopy=False, states=active)
    ):
        opt.enqueue_trial(study.x0, user_attrs={"role": "start"})
    return opt


# ---------------------------------------------------------------------------------------
# bookkeeping of trials
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TrialCounts:
    """Trials of a study by state (``finished`` = complete + pruned, what the budget counts)."""

    complete: int
    pruned: int
    running: int
    waiting: int
    failed: int

    @property
    def finished(self) -> int:
        """Complete and pruned (infeasible) trials."""
        return self.complete + self.pruned


def count_trials(trials: Sequence[FrozenTrial]) -> TrialCounts:
    """Count ``trials`` by state."""
    by = {s: 0 for s in TrialState}
    for t in trials:
        by[t.state] += 1
    return TrialCounts(
        complete=by[TrialState.COMPLETE],
        pruned=by[TrialState.PRUNED],
        running=by[TrialState.RUNNING],
        waiting=by[TrialState.WAITING],
        failed=by[TrialState.FAIL],
    )


def _host_id() -> str:
    """This machine: host name and boot id (a pid means something only within one boot)."""
    boot = ""
    with contextlib.suppress(OSError):
        boot = Path("/proc/sys/kernel/random/boot_id").read_text().strip()[:8]
    return f"{socket.gethostname()}/{boot}"


def _pid_alive(pid: int) -> bool:
    """The process exists and is not a zombie (a killed worker may wait unreaped)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    with contextlib.suppress(OSError, IndexError):
        stat = Path(f"/proc/{pid}/stat").read_text()
        if stat[stat.rindex(")") + 2] in "ZX":
            return False
    return True


def fail_dead_trials(
    opt: optuna.Study, storage: optuna.storages.BaseStorage, *, unnamed_after: float = 30.0
) -> list[int]:
    """Mark ``FAIL`` the running trials of processes that died (``kill -9``, crash).

    Trials started on this host whose process no longer exists fail at once; trials of
    other hosts fail through Optuna's heartbeat once stale (``3 * heartbeat`` seconds).
    A trial whose process died between creating it and its first heartbeat has no
    heartbeat to go stale and would stay running forever; a live worker names itself
    (user attribute ``worker``) at once, so a running trial still unnamed
    ``unnamed_after`` seconds after its start is failed too. Returns the numbers of the
    trials failed here.

    Args:
        opt: the study, loaded from ``storage``.
        storage: the storage ``opt`` was created or loaded with (written through its
            public :class:`optuna.storages.BaseStorage` methods).
        unnamed_after: seconds after its start an unnamed running trial is given up.
    """
    me = _host_id()
    study_id = storage.get_study_id_from_name(opt.study_name)
    now = datetime.datetime.now()  # Optuna stores naive local start times
    failed: list[int] = []
    for t in opt.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        w = t.user_attrs.get("worker")
        if w is None:
            age = (now - t.datetime_start).total_seconds() if t.datetime_start else 0.0
            cause = "worker process died before naming itself" if age > unnamed_after else ""
        elif w.get("host") == me and isinstance(w.get("pid"), int) and not _pid_alive(w["pid"]):
            cause = "worker process died"
        else:
            cause = ""
        if not cause:
            continue
        trial_id = storage.get_trial_id_from_study_id_trial_number(study_id, t.number)
        # another process may fail it (or the trial finish) first: then leave it
        with contextlib.suppress(optuna.exceptions.UpdateFinishedTrialError):
            storage.set_trial_user_attr(trial_id, "cause", cause)
            if storage.set_trial_state_values(trial_id, state=TrialState.FAIL):
                failed.append(t.number)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.storages.fail_stale_trials(opt)
    return failed


class _SurplusError(Exception):
    """The trials numbered before this one already fill the budget."""


def _same_params(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return a.keys() == b.keys() and all(a[k] == b[k] for k in a)


def make_trial_function(
    study: StudySpec, objective: Objective, budget: int
) -> Callable[[optuna.Trial], float]:
    """The Optuna objective: suggest the parameters, evaluate, store metrics and cause."""
    worker = {"host": _host_id(), "pid": os.getpid()}

    def run(trial: optuna.Trial) -> float:
        trial.set_user_attr("worker", worker)
        trials = trial.study.get_trials(deepcopy=False)
        ahead = sum(1 for t in trials if t.number < trial.number and t.state != TrialState.FAIL)
        if ahead >= budget:
            trial.set_user_attr("cause", f"surplus: the budget of {budget} was already filled")
            raise _SurplusError
        if trial.user_attrs.get("role") == "start" and any(
            t.number < trial.number
            and t.user_attrs.get("role") == "start"
            and t.state != TrialState.FAIL
            for t in trials
        ):  # two runs enqueued the starting gait at the same moment: keep the first
            trial.set_user_attr("cause", "surplus: the starting gait is already a trial")
            raise _SurplusError
        params = {
            p.path: trial.suggest_float(p.path, p.low, p.high, log=p.log, step=p.step)
            for p in study.parameters
        }
        # an identical parameter set already evaluated: reuse its result (deterministic)
        for t in trials:
            if (
                t.number != trial.number
                and t.state in FINISHED_STATES
                and _same_params(t.params, params)
            ):
                trial.set_user_attr("duplicate_of", t.number)
                for k in ("metrics", "cause", "infeasible"):
                    if k in t.user_attrs:
                        trial.set_user_attr(k, t.user_attrs[k])
                if t.state == TrialState.PRUNED:
                    raise optuna.TrialPruned(t.user_attrs.get("cause", "infeasible"))
                return float(t.value)  # type: ignore[arg-type]
        t0 = time.perf_counter()
        ev = evaluate(params, study, objective)
        trial.set_user_attr("eval_s", round(time.perf_counter() - t0, 4))
        trial.set_user_attr("metrics", {k: v for k, v in ev.metrics.items() if math.isfinite(v)})
        if not ev.feasible:
            trial.set_user_attr("cause", ev.cause)
            trial.set_user_attr("infeasible", ev.kind)
            raise optuna.TrialPruned(ev.cause)
        return ev.value

    return run


# ---------------------------------------------------------------------------------------
# workers
# ---------------------------------------------------------------------------------------


def _die_with_parent() -> None:
    """Linux: ask the kernel to SIGKILL this process when its parent dies."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def run_worker(
    study: StudySpec,
    storage_url: str,
    budget: int,
    *,
    seed: int,
    objective: Objective | None = None,
    parent_pid: int | None = None,
    poll: float = 0.5,
    deadline: float | None = None,
    target: float | None = None,
) -> int:
    """Run trials on the stored study until ``budget`` trials are finished.

    Also stops, before starting another trial, once the clock passes ``deadline`` or a
    finished trial reached ``target`` (the trial under way is finished first).

    This is what each ``--jobs`` process runs; it can also be called directly (one
    machine of several, in tests). Returns the number of trials this worker finished.

    Args:
        study: the study (its storage entry must exist: :func:`open_study`).
        storage_url: RDB URL of the storage.
        budget: finished trials to reach, counted over all workers.
        seed: this worker's sampler seed.
        objective: the objective (default: the study's).
        parent_pid: stop when the process that started this one is gone.
        poll: seconds between checks while the last trials run elsewhere.
        deadline: wall-clock time (``time.time()``, [s]) after which no trial starts.
        target: a criterion value [N·m] good enough to stop at: no trial starts once a
            complete trial has a value ``<= target``.
    """
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
    fn = objective or resolve_objective(study.objective, study.source)
    storage = make_storage(storage_url, heartbeat=study.heartbeat)
    opt = optuna.load_study(
        study_name=study.name, storage=storage, sampler=make_sampler(study, seed=seed)
    )
    objective_fn = make_trial_function(study, fn, budget)
    current: list[int] = []

    def trial_fn(trial: optuna.Trial) -> float:
        current[:] = [trial.number]
        return objective_fn(trial)

    done = [0]

    def count(_: optuna.Study, trial: FrozenTrial) -> None:
        done[0] += trial.state in FINISHED_STATES

    while True:
        if parent_pid is not None and os.getppid() != parent_pid:
            return done[0]
        fail_dead_trials(opt, storage, unnamed_after=3 * study.heartbeat)
        c = stored_counts(opt)
        if c.finished >= budget or stop_reached(opt, deadline=deadline, target=target):
            return done[0]
        if c.finished + c.running >= budget:
            time.sleep(poll)  # the last trials run elsewhere; wait in case one dies
            continue
        current.clear()
        try:
            opt.optimize(trial_fn, n_trials=1, catch=(_SurplusError,), callbacks=[count])
        except ValueError:
            if not _taken_by_another_worker(opt, current):
                raise
            # Optuna let two processes pop the same enqueued trial (optuna/optuna#4621):
            # the other one finished it first, and telling it again is refused; go on


def stop_reached(
    opt: optuna.Study, *, deadline: float | None = None, target: float | None = None
) -> bool:
    """Whether the clock passed ``deadline`` ([s], ``time.time()``) or a complete trial
    of ``opt`` has a value ``<= target`` (see :func:`run_worker`)."""
    if deadline is not None and time.time() >= deadline:
        return True
    if target is None:
        return False
    return any(
        t.value is not None and t.value <= target
        for t in opt.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    )


def _taken_by_another_worker(opt: optuna.Study, current: list[int]) -> bool:
    """Whether the trial this worker was running is stored finished although its own
    tell was refused: another process popped the same trial and finished it first. (An
    error of the objective leaves the trial FAIL, never finished.)"""
    if not current:
        return False
    trial = next((t for t in opt.get_trials(deepcopy=False) if t.number == current[0]), None)
    return trial is not None and trial.state in FINISHED_STATES


def _worker_entry(
    study: StudySpec,
    storage_url: str,
    budget: int,
    seed: int,
    objective: Objective | None,
    parent_pid: int,
    deadline: float | None = None,
    target: float | None = None,
) -> None:
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides; it terminates us
    try:
        run_worker(
            study,
            storage_url,
            budget,
            seed=seed,
            objective=objective,
            parent_pid=parent_pid,
            deadline=deadline,
            target=target,
        )
    except HarmonicGaitError as exc:
        print(f"hgait optimize worker: error: {exc}", file=sys.stderr)
        sys.exit(2)


def worker_seed(study: StudySpec, index: int, nonce: int) -> int:
    """A distinct, reproducible sampler seed per worker and launch."""
    host = int(hashlib.sha256(_host_id().encode()).hexdigest()[:8], 16)
    return int(np.random.SeedSequence([study.seed, index, nonce, host]).generate_state(1)[0])


# ---------------------------------------------------------------------------------------
# the run
# ---------------------------------------------------------------------------------------


@dataclass
class OptimisationResult:
    """What a run measured and wrote.

    Attributes:
        study_name: name of the study in the storage.
        storage: storage URL (password hidden).
        out: output folder.
        budget: finished trials asked for.
        counts: trials by state at the end.
        start_value: criterion of the starting gait in [N·m] (``nan`` if infeasible).
        best_value: best criterion in [N·m].
        best_number: number of the best trial.
        best_params: its parameters (path -> value).
        wall_time: wall time of this run in [s].
        files: files written.
    """

    study_name: str
    storage: str
    out: Path
    budget: int
    counts: TrialCounts
    start_value: float
    best_value: float
    best_number: int
    best_params: dict[str, float]
    wall_time: float
    files: list[Path] = field(default_factory=list)

    @property
    def ratio(self) -> float:
        """``best_value / start_value``."""
        return self.best_value / self.start_value if self.start_value else math.nan


def optimise(
    study: StudySpec,
    *,
    out: str | Path,
    storage: str | None = None,
    trials: int | None = None,
    jobs: int = 1,
    objective: Objective | None = None,
    progress: bool = True,
    report: bool = True,
    command: str | None = None,
    deadline: float | None = None,
    target: float | None = None,
    gait_file: str = "best_gait.toml",
    gait_name: str | None = None,
    report_notes: Sequence[str] = (),
    value_label: str | None = None,
) -> OptimisationResult:
    """Run (or resume) a study with ``jobs`` worker processes and write the results.

    Args:
        study: the validated study.
        out: output folder (best gait, report, trial table, default SQLite storage).
        storage: RDB URL (default ``sqlite:///OUT/study.db``).
        trials: budget of finished trials (default ``study.trials``).
        jobs: worker processes on this machine (spawned).
        objective: the objective (default: the study's); must be importable by name.
        progress: show a tqdm bar with the best value so far.
        report: write ``report.md`` and its figures (needs two extra evaluations).
        command: the command line, recorded in ``best_gait.toml``.
        deadline: wall-clock time (``time.time()``, [s]) after which no trial starts.
        target: stop once a complete trial has a criterion ``<= target`` [N·m].
        gait_file: name of the best gait's file in ``out``.
        gait_name: ``gait.name`` of the best gait (default ``<start name>-optimised``).
        report_notes: extra lines for ``report.md``, after its summary.
        value_label: what a trial's value is, for the files (default: the criterion's
            label; another objective may minimise something else).

    Raises:
        ConfigError: bad budget, jobs, output folder, storage, sampler, objective or
            criterion (checked before anything is created), or a stored study that differs.
        HarmonicGaitError: a worker stopped on an error.
    """
    out = Path(out)
    url = storage or default_storage(out)
    budget = study.trials if trials is None else int(trials)
    fn = check_run(study, out=out, storage=url, trials=budget, jobs=jobs, objective=objective)
    if value_label is None and getattr(fn, "value_label", None):
        # an objective's own label; "{criterion}" in it names the study's criterion
        value_label = str(fn.value_label).replace("{criterion}", study.criterion.label)  # type: ignore[attr-defined]
    out.mkdir(parents=True, exist_ok=True)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    t0 = time.perf_counter()
    store = make_storage(url, heartbeat=study.heartbeat)
    opt = open_study(study, store)
    fail_dead_trials(opt, store, unnamed_after=3 * study.heartbeat)
    nonce = len(opt.get_trials(deepcopy=False))
    ctx = multiprocessing.get_context("spawn")
    procs = [
        ctx.Process(
            target=_worker_entry,
            args=(
                study,
                url,
                budget,
                worker_seed(study, i, nonce),
                objective,
                os.getpid(),
                deadline,
                target,
            ),
            name=f"hgait-optimize-{i}",
        )
        for i in range(jobs)
    ]
    for p in procs:
        p.start()
    try:
        _monitor(opt, procs, budget, progress)
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
            p.join(timeout=10)
    failed = [p for p in procs if p.exitcode not in (0, None)]
    if failed:
        raise HarmonicGaitError(
            f"worker {failed[0].name} stopped with exit code {failed[0].exitcode}; "
            "its error is printed above"
        )
    wall = time.perf_counter() - t0
    return write_results(
        study,
        opt,
        out,
        fn,
        budget=budget,
        storage_url=url,
        wall_time=wall,
        report=report,
        command=command,
        gait_file=gait_file,
        gait_name=gait_name,
        report_notes=report_notes,
        value_label=value_label,
    )


def check_run(
    study: StudySpec,
    *,
    out: Path,
    storage: str,
    trials: int,
    jobs: int,
    objective: Objective | None = None,
) -> Objective:
    """Check every argument of a run before any folder or database exists.

    Returns the objective (the study's unless ``objective`` is given).

    Raises:
        ConfigError: ``trials`` or ``jobs`` below 1, an ``out`` (or SQLite folder) that is
            a file, a storage URL that is not an RDB URL, a sampler whose package is
            missing, an objective that cannot be imported, or a criterion it cannot
            compute (:func:`check_criterion`).
    """
    if trials < 1:
        raise ConfigError("--trials", "trials", trials, "a budget of at least 1 trial")
    if jobs < 1:
        raise ConfigError("--jobs", "jobs", jobs, "at least 1 worker process")
    for folder, flag in ((out, "--out"), (_parent(sqlite_path(storage)), "--storage")):
        check_output_folder(folder, source=flag)
    check_storage_url(storage)
    make_sampler(study)
    fn = objective or resolve_objective(study.objective, study.source)
    check_criterion(study, fn)
    return fn


def _parent(path: Path | None) -> Path:
    return Path(".") if path is None else path.parent


def stored_counts(opt: optuna.Study) -> TrialCounts:
    """Trials of the stored study by state (one read; Optuna caches finished trials)."""
    return count_trials(opt.get_trials(deepcopy=False))


def _monitor(opt: optuna.Study, procs: list[Any], budget: int, progress: bool) -> None:
    """Show progress (finished trials, best value) until every worker has exited."""
    from harmonic_gait.viz.progress import progress_bar

    c = stored_counts(opt)
    bar = progress_bar(
        total=budget,
        initial=min(c.finished, budget),
        unit="trial",
        enabled=progress,
        dynamic_ncols=True,
    )
    try:
        while any(p.is_alive() for p in procs):
            time.sleep(1.0)
            c = stored_counts(opt)
            try:
                best = f"{opt.best_value:.4g}"
            except ValueError:
                best = "-"
            bar.n = min(c.finished, budget)
            bar.set_postfix(best=best, infeasible=c.pruned, running=c.running, refresh=False)
            bar.refresh()
            if any(p.exitcode not in (0, None) for p in procs):
                return
    finally:
        bar.close()


# ---------------------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------------------


def start_trial(opt: optuna.Study) -> FrozenTrial | None:
    """The finished trial of the starting gait (``role = "start"``), if any."""
    for t in opt.get_trials(deepcopy=False, states=FINISHED_STATES):
        if t.user_attrs.get("role") == "start":
            return t
    return None


@dataclass(frozen=True)
class ConvergenceData:
    """What ``convergence.png`` shows: the finished trials of a study by number.

    Infeasible (pruned) trials have no criterion: they are listed by number only and
    never enter ``value`` or ``best_so_far``.

    Attributes:
        number: numbers of the feasible (complete) trials, ascending.
        value: their criterion in [N·m], same order.
        best_so_far: running minimum of ``value`` in [N·m] (feasible trials only).
        infeasible: numbers of the infeasible (pruned) trials, ascending.
        start_value: criterion of the starting gait in [N·m] (``nan`` when it is
            infeasible or not finished).
    """

    number: NDArray[np.int64]
    value: NDArray[np.float64]
    best_so_far: NDArray[np.float64]
    infeasible: NDArray[np.int64]
    start_value: float


def convergence_data(opt: optuna.Study) -> ConvergenceData:
    """The :class:`ConvergenceData` of a stored study."""
    ok = sorted(
        opt.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)), key=lambda t: t.number
    )
    pruned = opt.get_trials(deepcopy=False, states=(TrialState.PRUNED,))
    value = np.array([float(t.value) for t in ok if t.value is not None], dtype=float)
    start = start_trial(opt)
    start_value = (
        float(start.value)
        if start is not None and start.state == TrialState.COMPLETE and start.value is not None
        else math.nan
    )
    return ConvergenceData(
        number=np.array([t.number for t in ok], dtype=np.int64),
        value=value,
        best_so_far=np.minimum.accumulate(value) if value.size else value,
        infeasible=np.array(sorted(t.number for t in pruned), dtype=np.int64),
        start_value=start_value,
    )


def best_gait(study: StudySpec, trial: FrozenTrial, *, name: str | None = None) -> Gait:
    """The gait of ``trial``, named ``name`` (default ``<start name>-optimised``), with the
    start's steps."""
    gait = study.gait_of(trial.params, name=name or f"{study.start.gait.name}-optimised")
    if study.gait_steps is not None:
        gait = gait.with_overrides({"gait.steps": study.gait_steps})
    return gait


def best_gait_text(
    study: StudySpec,
    trial: FrozenTrial,
    *,
    command: str | None = None,
    name: str | None = None,
    value_label: str | None = None,
) -> str:
    """The best gait as a gait file, with comments naming the study and the trial."""
    gait = best_gait(study, trial, name=name)
    label = value_label or f"Criterion ({study.criterion.label})"
    lines = [
        f"# Optimised gait: trial {trial.number} of study '{study.name}' ({study.source}).",
        f"# {label} over {study.steps} steady steps: {trial.value:.6g}",
        f"# (the study simulates {study.steps} steady steps; this file keeps the starting "
        "gait's `steps`).",
    ]
    if command:
        lines.append(f"# Produced by: {command}")
    varied = textwrap.wrap(
        f"Started from '{study.gait_ref}'; varied: {', '.join(p.path for p in study.parameters)}.",
        width=88,
    )
    lines += [f"# {line}" for line in varied]
    return "\n".join(lines) + "\n\n" + gait.to_toml()


def write_trials_csv(study: StudySpec, opt: optuna.Study, path: str | Path) -> Path:
    """The trial table: number, state, value, cause, timing, parameters, metrics."""
    params = [p.path for p in study.parameters]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["number", "state", "value", "role", "cause", "duration_s", *params, *METRIC_KEYS])
    for t in opt.get_trials(deepcopy=False):
        m = t.user_attrs.get("metrics", {})
        dur = t.duration.total_seconds() if t.duration is not None else ""
        w.writerow(
            [
                t.number,
                t.state.name,
                "" if t.value is None else repr(float(t.value)),
                t.user_attrs.get("role", ""),
                t.user_attrs.get("cause", ""),
                dur,
                *(repr(t.params[p]) if p in t.params else "" for p in params),
                *(repr(m[k]) if k in m else "" for k in METRIC_KEYS),
            ]
        )
    return write_text_atomic(path, buf.getvalue())


def write_results(
    study: StudySpec,
    opt: optuna.Study,
    out: str | Path,
    objective: Objective,
    *,
    budget: int,
    storage_url: str,
    wall_time: float,
    report: bool = True,
    command: str | None = None,
    gait_file: str = "best_gait.toml",
    gait_name: str | None = None,
    report_notes: Sequence[str] = (),
    value_label: str | None = None,
) -> OptimisationResult:
    """Write the best gait (``gait_file``, default ``best_gait.toml``, named ``gait_name``),
    ``trials.csv`` and (optionally) ``report.md`` with ``report_notes`` into ``out``."""
    out = Path(out)
    counts = count_trials(opt.get_trials(deepcopy=False))
    files = [write_trials_csv(study, opt, out / "trials.csv")]
    start = start_trial(opt)
    start_value = float(start.value) if start is not None and start.value is not None else math.nan
    try:
        best = opt.best_trial
    except ValueError:
        raise HarmonicGaitError(
            f"study '{study.name}': no feasible trial among {counts.finished} "
            "(every gait fell, was unreachable or was refused); see trials.csv for the causes"
        ) from None
    text = best_gait_text(study, best, command=command, name=gait_name, value_label=value_label)
    files.append(write_text_atomic(out / gait_file, text))
    result = OptimisationResult(
        study_name=study.name,
        storage=redact_url(storage_url),
        out=out,
        budget=budget,
        counts=counts,
        start_value=start_value,
        best_value=float(best.value),  # type: ignore[arg-type]
        best_number=best.number,
        best_params=dict(best.params),
        wall_time=wall_time,
        files=files,
    )
    if report:
        files.extend(
            write_report(
                study, opt, out, objective, result, notes=report_notes, gait_file=gait_file
            )
        )
    return result


def _fmt(v: float | int | str | None, digits: int = 4) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{digits}g}" if isinstance(v, float) else str(v)


if TYPE_CHECKING:  # the figures' type, beside the figures (matplotlib loads on use)
    from matplotlib.figure import Figure


def convergence_figure(opt: optuna.Study, label: str) -> Figure:
    """Criterion of every feasible trial and the best so far, against the trial number.

    Infeasible trials (pruned: the walk fell or broke a limit) have no value: they are
    marked by crosses in a strip of their own above the plot, and the best-so-far line
    runs through the feasible trials only (docs/method.md §8).
    """
    from matplotlib.ticker import MaxNLocator

    from harmonic_gait.viz.plotting import legend_beside, new_figure

    trials = [t for t in opt.get_trials(deepcopy=False) if t.state in FINISHED_STATES]
    fig, (rug, ax) = new_figure(
        2, 1, figsize=(8, 4.0), sharex=True, height_ratios=[0.5, 5.0], gridspec_kw={"hspace": 0}
    )
    ok = [t for t in trials if t.state == TrialState.COMPLETE]
    x = np.array([t.number for t in ok])
    y = np.array([t.value for t in ok], dtype=float)
    ax.plot(x, y, ".", color="tab:gray", label="feasible trial")
    if len(ok):
        order = np.argsort(x)
        ax.step(
            x[order],
            np.minimum.accumulate(y[order]),
            where="post",
            color="tab:blue",
            label="best so far (feasible)",
        )
        start = [t for t in ok if t.user_attrs.get("role") == "start"]
        start_value = start[0].value if start else None  # complete trials have a value
        if start_value is not None:
            ax.axhline(start_value, color="tab:green", ls="--", lw=1, label="starting gait")
    bad = [t.number for t in trials if t.state == TrialState.PRUNED]
    rug.plot(bad, np.zeros(len(bad)), "x", color="tab:red", ms=5, label="infeasible (no value)")
    rug.set_yticks([0.0], ["infeasible"])
    rug.tick_params(axis="x", bottom=False)
    rug.set_title(f"{len(ok)} feasible, {len(bad)} infeasible trials", fontsize=9)
    legend_beside(rug)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("trial number")
    ax.set_ylabel(label)
    ax.grid(alpha=0.3)
    legend_beside(ax)
    return fig


def plot_convergence(opt: optuna.Study, path: str | Path, label: str) -> Path:
    """Write :func:`convergence_figure` to ``path`` (``.png`` or ``.svg``)."""
    from harmonic_gait.viz.plotting import save_figure

    return save_figure(convergence_figure(opt, label), path)


def foot_moments_figure(before: Evaluation, after: Evaluation, title: str = "") -> Figure | None:
    """Horizontal moments of both feet, starting gait against the best, on one figure.

    Returns ``None`` if either evaluation kept no series.
    """
    from harmonic_gait.viz.plotting import LEFT_COLOR, RIGHT_COLOR, legend_beside, new_figure

    if before.series is None or after.series is None:
        return None
    fig, ax = new_figure(figsize=(10, 4))
    for ev, style, name in ((before, ":", "starting gait"), (after, "-", "best gait")):
        s = ev.series
        assert s is not None
        ax.plot(
            s["t"], s["moment_left"], style, color=LEFT_COLOR, lw=1, label=f"left foot, {name}"
        )
        ax.plot(
            s["t"], s["moment_right"], style, color=RIGHT_COLOR, lw=1, label=f"right foot, {name}"
        )
    ax.set_xlabel("t [s]")
    ax.set_ylabel("horizontal foot moment |M_h| [N·m]")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    legend_beside(ax)
    return fig


def plot_foot_moments(
    before: Evaluation, after: Evaluation, path: str | Path, title: str = ""
) -> Path | None:
    """Write :func:`foot_moments_figure` to ``path``; ``None`` if there is nothing to draw."""
    from harmonic_gait.viz.plotting import save_figure

    fig = foot_moments_figure(before, after, title)
    return None if fig is None else save_figure(fig, path)


def param_importances(opt: optuna.Study, min_trials: int = 10) -> dict[str, float]:
    """fANOVA importances of the parameters over the complete trials ({} if too few)."""
    ok = opt.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if len(ok) < min_trials or len(ok[0].params) < 2:
        return {}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return dict(optuna.importance.get_param_importances(opt))
    except (ValueError, RuntimeError, ImportError):
        return {}


def write_report(
    study: StudySpec,
    opt: optuna.Study,
    out: str | Path,
    objective: Objective,
    result: OptimisationResult,
    *,
    notes: Sequence[str] = (),
    gait_file: str = "best_gait.toml",
) -> list[Path]:
    """``report.md``: summary (and ``notes``), before/after table, parameters and figures.

    Evaluates the starting and the best gait once more for their foot-moment series.
    """
    out = Path(out)
    files: list[Path] = []
    label = study.criterion.label
    files.append(plot_convergence(opt, out / "convergence.png", label))
    best = opt.best_trial
    start = start_trial(opt)
    ev_before = evaluate(study.start, study, objective)
    ev_after = evaluate(best.params, study, objective)
    fm = plot_foot_moments(
        ev_before,
        ev_after,
        out / "foot_moments.png",
        f"study {study.name}: {study.steps} steady steps",
    )
    if fm is not None:
        files.append(fm)
    lines = [
        f"# Optimisation report: {study.name}",
        "",
        *_report_summary(study, opt, result, objective),
        *notes,
        "",
        *_report_before_after(start, best, ev_before),
        "",
        *_report_parameters(study, best, param_importances(opt)),
        "",
        *_report_figures(foot_moments=fm is not None, gait_file=gait_file),
    ]
    files.append(write_text_atomic(out / "report.md", "\n".join(lines)))
    return files


def infeasible_causes(opt: optuna.Study) -> dict[str, int]:
    """Infeasible (pruned) trials counted by kind (``fall``, ``zmp``, ``ik``, ``gait``, ...)."""
    causes: dict[str, int] = {}
    for t in opt.get_trials(deepcopy=False, states=(TrialState.PRUNED,)):
        key = str(t.user_attrs.get("infeasible", "other"))
        causes[key] = causes.get(key, 0) + 1
    return causes


def _report_summary(
    study: StudySpec, opt: optuna.Study, result: OptimisationResult, objective: Objective
) -> list[str]:
    """The bullet list: study, objective, sampler, trial counts, feasibility, causes.

    An objective may state its own rule of feasibility in a ``feasibility`` attribute
    (a sentence); the built-in ones follow docs/method.md §8.6.
    """
    c = result.counts
    rule = getattr(objective, "feasibility", None) or (
        "the walk ran to the end without a fall, every frame reachable, and "
        "(simulating objectives) the ZMP never left the support sole in single support of "
        f"{'the whole walk' if study.criterion.window == 'whole_walk' else 'the steady modules'}"
        " (minimum ZMP margin >= 0 m; below zero the foot was tipping); docs/method.md §8"
    )
    lines = [
        f"- study file: `{study.source}`; starting gait `{study.gait_ref}`; robot "
        f"`{study.robot or 'lab_biped (shipped)'}`",
        f"- objective `{study.objective}`, criterion: {study.criterion.label}, "
        f"{study.steps} steady steps per trial",
        f"- sampler `{study.sampler}` (seed {study.seed}); storage `{result.storage}`",
        f"- trials: {c.finished} finished of a budget of {result.budget} ({c.complete} feasible, "
        f"{c.pruned} infeasible, {c.failed} failed/lost, {c.running} running)",
        f"- feasible: {rule}",
        f"- wall time of this run: {result.wall_time:.1f} s",
    ]
    causes = infeasible_causes(opt)
    if causes:
        lines.append(
            "- infeasible trials by cause: "
            + ", ".join(f"{k}: {v}" for k, v in sorted(causes.items()))
        )
    return lines


def _ratio(after: float | None, before: float | None) -> float | None:
    """``after / before`` when both are finite numbers and ``before`` is not zero."""
    if not (isinstance(after, float) and isinstance(before, float)):
        return None
    return after / before if math.isfinite(before) and before != 0.0 else None


def _report_before_after(
    start: FrozenTrial | None, best: FrozenTrial, ev_before: Evaluation
) -> list[str]:
    """The before/after table: criterion and every stored metric, with their ratio."""
    lines = [
        "## Before and after",
        "",
        f"| metric | starting gait (trial {start.number if start else '-'}) "
        f"| best (trial {best.number}) | after / before |",
        "|---|---|---|---|",
    ]
    mb = dict(start.user_attrs.get("metrics", {})) if start else dict(ev_before.metrics)
    ma = dict(best.user_attrs.get("metrics", {}))
    vb = start.value if start is not None and start.value is not None else math.nan
    rows = [("criterion", vb, best.value)] + [
        (k, mb.get(k), ma.get(k)) for k in METRIC_KEYS if k in mb or k in ma
    ]
    for name, b, a in rows:
        lines.append(f"| {name} | {_fmt(b)} | {_fmt(a)} | {_fmt(_ratio(a, b), 3)} |")
    if start is not None and start.state == TrialState.PRUNED:
        lines.append(f"\nThe starting gait is infeasible: {start.user_attrs.get('cause', '')}")
    return lines


def _report_parameters(
    study: StudySpec, best: FrozenTrial, importances: dict[str, float]
) -> list[str]:
    """The parameter table: bounds, start, best and fANOVA importance."""
    lines = [
        "## Parameters",
        "",
        "| parameter | low | high | start | best | importance |",
        "|---|---|---|---|---|---|",
    ]
    for p in study.parameters:
        importance = _fmt(importances.get(p.path), 2) if importances else "-"
        lines.append(
            f"| `{p.path}` | {_fmt(p.low)} | {_fmt(p.high)} | {_fmt(p.start, 5)} | "
            f"{_fmt(best.params.get(p.path), 5)} | {importance} |"
        )
    return lines


def _report_figures(*, foot_moments: bool, gait_file: str = "best_gait.toml") -> list[str]:
    """The figure links and the list of files."""
    lines = ["## Figures", "", "![convergence](convergence.png)", ""]
    if foot_moments:
        lines += ["![foot moments before and after](foot_moments.png)", ""]
    lines += [
        f"Files: `{gait_file}` (a gait file for every command), `trials.csv` (every trial), "
        "this report.",
        "",
    ]
    return lines


__all__ = [
    "BUILTIN",
    "FINISHED_STATES",
    "MEASURED",
    "METRIC_KEYS",
    "ConvergenceData",
    "CriterionError",
    "Evaluation",
    "Objective",
    "OptimisationResult",
    "TrialCounts",
    "best_gait",
    "check_criterion",
    "check_run",
    "check_storage_url",
    "convergence_data",
    "count_trials",
    "criterion_metrics",
    "criterion_value",
    "default_storage",
    "evaluate",
    "fail_dead_trials",
    "infeasible_causes",
    "make_sampler",
    "make_storage",
    "open_study",
    "optimise",
    "redact_url",
    "resolve_objective",
    "run_worker",
    "simulation_evaluation",
    "simulation_metrics",
    "simulation_objective",
    "simulation_series",
    "start_trial",
    "stop_reached",
    "stored_counts",
    "write_results",
    "write_trials_csv",
    "zmp_objective",
]
