"""The fleet planner: per machine, payload levels, weighbridge readings, calibration sessions,
the Figure 3.4 session and regular sessions, each with its own seed (``plan_fleet``,
``iter_fleet``).

Seeds are keyed by machine name, so adding or reordering machines leaves every other machine's
sessions unchanged; every plan can be rebuilt from its fields (``lib.sim.scenarios.build_session``).

Sources: thesis 3.5.1 (weighbridge ±20 kg; a load stays in the bucket for several sessions),
3.1.2 (empty + near-max calibration lifts). Every other figure is an [L] estimate, named as a
constant.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from lib.sim.inputs import SessionInputs
from lib.sim.scenarios import (
    FIG34_PAYLOAD_KG,
    FS_HZ_DEFAULT,
    REGULAR_SCENARIOS,
    SCENARIOS,
    build_session,
    check_payload,
    resolve_machine,
)
from lib.sim.signals import check_duration, check_fs, uniform

if TYPE_CHECKING:
    from lib.sim.fleet import Machine

WEIGHBRIDGE_SIGMA_KG = 10.0  # weighbridge error N(0, 10 kg) ...
WEIGHBRIDGE_LIMIT_KG = 20.0  # ... clipped to its certified ±20 kg (thesis 3.5.1)
PAYLOAD_MAX_FRACTION = 0.55  # highest payload level, fraction of full scale [brief]
PAYLOAD_MIN_FRACTION = 0.05  # lowest non-empty level (a partial bucket) [L]
PAYLOAD_ROUND_KG = 10.0  # payload levels are rounded to this
MIN_SESSIONS_PER_LEVEL = 2  # a load stays in the bucket for several sessions (thesis)
CALIBRATION_LOAD_FRACTION = (0.95, 1.0)  # loaded calibration lift: of rated payload [L]

# share of the regular sessions per scenario when ``scenario_weights`` is None (keys: the
# catalogue's REGULAR_SCENARIOS, in its order: the draw order follows it)
DEFAULT_SCENARIO_WEIGHTS: dict[str, float] = {
    "stationary": 0.25,
    "driving": 0.20,
    "accel_brake": 0.15,
    "incline": 0.15,
    "engine_speed": 0.15,
    "distribution": 0.10,
}


@dataclass(frozen=True)
class SessionRecipe:
    """What ``lib.sim.scenarios.build_session`` needs to rebuild a session's inputs: a few
    numbers instead of its arrays (what a cluster task receives)."""

    machine: str
    scenario: str
    payload_kg: float
    duration_s: float | None  # None: the scenario sets it (calibration, fig34)
    seed: int
    fs_hz: float

    def build(self):  # -> Scenario
        """The session's inputs, tags and extras, as the planner built them."""
        return build_session(
            self.machine,
            self.scenario,
            self.payload_kg,
            self.duration_s,
            self.seed,
            fs_hz=self.fs_hz,
        )


@dataclass
class SessionPlan:
    """One weighing session: which machine, what scenario, and its inputs.

    A *lazy* plan (``iter_fleet(..., lazy=True)``) has ``inputs=None`` and no tags yet: its
    ``recipe`` rebuilds them (``materialize``) where the session is integrated.
    """

    log_id: str
    machine: str
    scenario: str  # e.g. "stationary", "driving", "accel_brake", "incline", ...
    tags: list[str]
    seed: int
    weighbridge_payload_kg: float  # what the weighbridge said (±20 kg certified)
    calibration: bool
    inputs: SessionInputs | None
    extra: dict = field(default_factory=dict)
    recipe: SessionRecipe | None = None

    @property
    def n_steps(self) -> int:
        """Input samples of the session (known before a lazy plan is built)."""
        if self.inputs is not None:
            return self.inputs.n_steps
        return int(round(self.recipe.duration_s * self.recipe.fs_hz))

    @property
    def duration_s(self) -> float:
        """Session length in seconds, as ``SessionInputs.duration_s`` gives it."""
        if self.inputs is not None:
            return self.inputs.duration_s
        return self.n_steps / self.recipe.fs_hz


def materialize(plan: SessionPlan) -> SessionPlan:
    """A lazy plan with its inputs built (a built plan as it is); the built session must last
    what the plan said, or the log's start times would not match the manifest."""
    if plan.inputs is not None:
        return plan
    built = plan.recipe.build()
    if built.inputs.n_steps != plan.n_steps:
        raise RuntimeError(
            f"{plan.log_id}: rebuilt session has {built.inputs.n_steps} samples, the plan "
            f"{plan.n_steps}: the scenario is not deterministic in its recipe"
        )
    return replace(plan, tags=built.tags, inputs=built.inputs, extra={**plan.extra, **built.extra})


def machine_seed_sequence(seed: int, machine_name: str) -> np.random.SeedSequence:
    """Per-machine stream keyed by the machine's *name* (CRC-32), not its list position, so
    adding or reordering machines leaves every other machine's sessions unchanged."""
    return np.random.SeedSequence(seed, spawn_key=(zlib.crc32(machine_name.encode()),))


def _seed_int(ss: np.random.SeedSequence) -> int:
    """A 63-bit integer seed (fits int64 columns) from a spawned SeedSequence."""
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


def payload_levels(machine: Machine, n_payloads: int, rng: np.random.Generator) -> list[float]:
    """0 kg plus ``n_payloads − 1`` distinct levels over 5–55 % of full scale (stratified).

    One level per equal-width stratum, drawn in the stratum's middle 80 %, rounded to 10 kg:
    levels are spread over the range and at least ~20 % of a stratum apart (a few hundred kg
    for the fleet's sizes, like separate gravel loads).
    """
    if n_payloads < 1:
        raise ValueError(f"n_payloads must be >= 1, got {n_payloads!r}")
    lo = PAYLOAD_MIN_FRACTION * machine.full_scale_load_kg
    hi = PAYLOAD_MAX_FRACTION * machine.full_scale_load_kg
    edges = np.linspace(lo, hi, n_payloads)  # n_payloads - 1 strata
    levels = [0.0]
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        w = b - a
        levels.append(
            PAYLOAD_ROUND_KG * round(uniform(rng, (a + 0.1 * w, b - 0.1 * w)) / PAYLOAD_ROUND_KG)
        )
    if len(set(levels)) != len(levels):
        raise ValueError(f"n_payloads {n_payloads} too many distinct levels for {machine.name}")
    return levels


def weighbridge_reading(payload_kg: float, rng: np.random.Generator) -> float:
    """What the weighbridge says: true + N(0, 10 kg) clipped to ±20 kg; 0 kg stays 0 (an empty
    bucket needs no loaded weighing)."""
    if payload_kg == 0:
        return 0.0
    err = float(
        np.clip(rng.normal(0.0, WEIGHBRIDGE_SIGMA_KG), -WEIGHBRIDGE_LIMIT_KG, WEIGHBRIDGE_LIMIT_KG)
    )
    return round(payload_kg + err, 1)


def _check_weights(scenario_weights: Mapping[str, float] | None) -> dict[str, float]:
    weights = dict(DEFAULT_SCENARIO_WEIGHTS if scenario_weights is None else scenario_weights)
    for name, w in weights.items():
        if name not in REGULAR_SCENARIOS:
            raise ValueError(
                f"scenario_weights: unknown scenario {name!r} (choose from "
                f"{list(REGULAR_SCENARIOS)}; calibration/fig34 are added by the planner)"
            )
        if not (math.isfinite(w) and w >= 0):
            raise ValueError(f"scenario_weights: weight of {name!r} must be >= 0, got {w!r}")
    if sum(weights.values()) <= 0:
        raise ValueError("scenario_weights: at least one weight must be positive")
    return {k: v for k, v in weights.items() if v > 0}


def iter_fleet(
    machines: Sequence[Machine] | Sequence[str],
    hours_per_machine: float,
    session_s: tuple[float, float],
    n_payloads: int,
    seed: int,
    scenario_weights: Mapping[str, float] | None = None,
    *,
    include_fig34: bool = False,
    fs_hz: float = FS_HZ_DEFAULT,
    payloads_kg: Sequence[float] | None = None,
    lazy: bool = False,
) -> Iterator[SessionPlan]:
    """Generator form of ``plan_fleet``: yields one session at a time (bounded memory).

    ``lazy``: regular sessions come without their inputs (``SessionPlan.recipe`` rebuilds them,
    ``materialize``); the plans are otherwise the same, draw for draw.
    """
    if not (math.isfinite(hours_per_machine) and hours_per_machine > 0):
        raise ValueError(f"hours_per_machine must be positive, got {hours_per_machine!r}")
    if len(session_s) != 2:
        raise ValueError(f"session_s must be (min_s, max_s), got {session_s!r}")
    s_min, s_max = (float(x) for x in session_s)
    for x in (s_min, s_max):
        check_duration(x, "session_s")
    if s_min > s_max:
        raise ValueError(f"session_s: min {s_min} > max {s_max}")
    if n_payloads < 1:
        raise ValueError(f"n_payloads must be >= 1, got {n_payloads!r}")
    check_fs(fs_hz)
    weights = _check_weights(scenario_weights)
    resolved = [resolve_machine(m) for m in machines]
    names = [m.name for m in resolved]
    if len(set(names)) != len(names):
        raise ValueError(f"machines: duplicate machine in {names}")
    for m in resolved:
        if payloads_kg is not None:
            for p in payloads_kg:
                check_payload(m, float(p))
    for m in resolved:
        yield from _plan_machine(
            m,
            hours_per_machine * 3600.0,
            (s_min, s_max),
            n_payloads,
            seed,
            weights,
            include_fig34=include_fig34,
            fs_hz=fs_hz,
            payloads_kg=payloads_kg,
            lazy=lazy,
        )


def plan_fleet(
    machines: Sequence[Machine] | Sequence[str],
    hours_per_machine: float,
    session_s: tuple[float, float],
    n_payloads: int,
    seed: int,
    scenario_weights: Mapping[str, float] | None = None,
    *,
    include_fig34: bool = False,
    fs_hz: float = FS_HZ_DEFAULT,
    payloads_kg: Sequence[float] | None = None,
    lazy: bool = False,
) -> list[SessionPlan]:
    """Plan every machine's weighing sessions (see ``_plan_machine``); deterministic in ``seed``.

    Note: each plan holds its input arrays (~11 float arrays × 100 Hz); for many hours use
    ``iter_fleet`` and simulate session by session.
    """
    return list(
        iter_fleet(
            machines,
            hours_per_machine,
            session_s,
            n_payloads,
            seed,
            scenario_weights,
            include_fig34=include_fig34,
            fs_hz=fs_hz,
            payloads_kg=payloads_kg,
            lazy=lazy,
        )
    )


def _plan_machine(
    machine: Machine,
    target_s: float,
    session_s: tuple[float, float],
    n_payloads: int,
    seed: int,
    weights: Mapping[str, float],
    *,
    include_fig34: bool,
    fs_hz: float,
    payloads_kg: Sequence[float] | None,
    lazy: bool = False,
) -> Iterator[SessionPlan]:
    """One machine's sessions: two calibration lifts (empty, 95–100 % of rated load),
    optionally fig34, then regular sessions until ``target_s`` is reached: all sessions count,
    and the total stays within one ``session_s[0]`` of it (the calibration lifts alone may
    exceed a tiny target). Logs are numbered ``<machine>_0000`` upwards in that order.

    Regular sessions are split into contiguous blocks (at least ``MIN_SESSIONS_PER_LEVEL``
    each; with too few sessions some non-zero levels are dropped), one per payload level in a
    random order: a load stays in the bucket for several sessions and is weighed once (its
    weighbridge reading is shared by the block), as in the thesis.
    """
    ss = machine_seed_sequence(seed, machine.name)
    plan_rng = np.random.default_rng(ss.spawn(1)[0])
    if payloads_kg is None:
        levels = payload_levels(machine, n_payloads, plan_rng)
    else:
        levels = [float(p) for p in payloads_kg]
    cal_load = PAYLOAD_ROUND_KG * round(
        min(
            uniform(plan_rng, CALIBRATION_LOAD_FRACTION) * machine.rated_payload_kg,
            PAYLOAD_MAX_FRACTION * machine.full_scale_load_kg,
        )
        / PAYLOAD_ROUND_KG
    )
    specials: list[tuple[str, float, float]] = [  # (scenario, true payload, weighbridge)
        ("calibration", 0.0, 0.0),
        ("calibration", float(cal_load), weighbridge_reading(float(cal_load), plan_rng)),
    ]
    if include_fig34 and machine.name == "L60H":
        # the thesis's 3 636 kg is the weighbridge's reading; the true mass differs by its error
        err = weighbridge_reading(FIG34_PAYLOAD_KG, plan_rng) - FIG34_PAYLOAD_KG
        specials.append(("fig34", round(FIG34_PAYLOAD_KG - err, 1), FIG34_PAYLOAD_KG))
    count = 0
    used_s = 0.0

    def make(
        scenario: str, payload: float, duration: float | None, reading: float, extra: dict[str, Any]
    ) -> SessionPlan:
        nonlocal count, used_s
        session_seed = _seed_int(ss.spawn(1)[0])
        recipe = SessionRecipe(machine.name, scenario, payload, duration, session_seed, fs_hz)
        log_id = f"{machine.name}_{count:04d}"
        count += 1
        plan = SessionPlan(
            log_id=log_id,
            machine=machine.name,
            scenario=scenario,
            tags=[],
            seed=session_seed,
            weighbridge_payload_kg=reading,
            calibration=scenario == "calibration",
            inputs=None,
            extra=dict(extra),
            recipe=recipe,
        )
        if not lazy or duration is None:  # a scenario that sets its own length is built now
            built = SCENARIOS[scenario](
                machine, payload, duration, np.random.default_rng(session_seed), fs_hz=fs_hz
            )
            plan = replace(
                plan, tags=built.tags, inputs=built.inputs, extra={**extra, **built.extra}
            )
        used_s += plan.duration_s
        return plan

    for scenario, payload, reading in specials:
        yield make(scenario, payload, None, reading, {"payload_level": None})
    # regular sessions: durations first, then payload blocks, then scenarios
    durations: list[float] = []
    remaining = target_s - used_s
    while remaining >= session_s[0]:
        d = min(remaining, uniform(plan_rng, session_s))
        d = round(d * fs_hz) / fs_hz
        durations.append(d)
        remaining -= d
    n = len(durations)
    if n == 0:
        return
    order = [int(i) for i in plan_rng.permutation(len(levels))]
    n_used = min(len(levels), max(1, n // MIN_SESSIONS_PER_LEVEL))
    if n_used < len(levels):  # too few sessions for every level: keep 0 kg, drop others
        zero = levels.index(0.0) if 0.0 in levels else None
        others = [i for i in order if i != zero]
        keep = order[:n_used] if zero is None else [zero, *others[: n_used - 1]]
        order = [i for i in order if i in keep]
    readings = {i: weighbridge_reading(levels[i], plan_rng) for i in order}
    blocks = np.array_split(np.arange(n), len(order))
    names = list(weights)
    p = np.array([weights[k] for k in names], dtype=float)
    scenarios = [str(s) for s in plan_rng.choice(names, size=n, p=p / p.sum())]
    for level_idx, block in zip(order, blocks, strict=True):
        for j in block:
            yield make(
                scenarios[j],
                levels[level_idx],
                durations[j],
                readings[level_idx],
                {"payload_level": level_idx, "requested_duration_s": durations[j]},
            )
