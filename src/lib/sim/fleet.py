"""The simulated fleet: eight wheel loaders sized after the thesis's Volvo models.

Every figure carries its source and confidence from ``docs/physics.md``
([H] public source, [M] several sources agree / close proxy, [L] physically consistent
estimate). The fleet is *sized after* the thesis's models; it is not manufacturer data.

Coordinates are planar (x forward, z up) in the front-frame system: origin at the boom
pivot, machine level. Boom angles are the angle of the pivot→bucket-pin line above the
frame's x axis (positive up). Bucket angles use the same rotation sense (+ = roll back).

Design rules (all [L], see each field's ``Source``): the four classes physics.md tabulates
(L60H, L120H, L220H, L350H) take its bore, rod, boom length, moment arm and masses; the other
four interpolate them by operating mass. A fleet-wide lift-cylinder shape, scaled per class,
gives the tabulated level-boom moment arm. Bucket and payload CoGs are physical, inside the
bucket and scaled with its depth (from its capacity). Statics follow the simulator's linkage
model: with the tilt cylinder locked the bucket turns G = tilt_levelling_gain per radian of
boom, so by virtual work the lift cylinders see the bucket and payload weights at
x_pin + G (x_cog - x_pin) and the tilt linkage carries the rest of the load moment. The boom
CoG (0.35-0.55 L) is the one figure fitted to physics.md's empty / full static head pressures
(equal and opposite errors; L350H hits the 0.35 L bound and stays ~14 % high when full,
physics.md's row being inconsistent with its own masses and geometry). The boom's +-35 deg
travel is one the L120H's [H] pump fills in ~6 s; the other machines' pump flow scales with
their swept volume (the same raise time). The BSS restrictor makes the boom mode's damping ratio
0.12 friction included, and the tyres give a 1.6 Hz body pitch mode (geometric mean empty /
rated).
``fleet_table()`` and ``sources_table(name)`` list everything with its confidence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Literal

import pandas as pd

from lib.sim import friction

Confidence = Literal["H", "M", "L"]


@dataclass(frozen=True)
class Source:
    """Where a figure comes from and how far to trust it."""

    text: str
    confidence: Confidence


@dataclass(frozen=True)
class Machine:
    """One wheel loader model: every figure the simulator and the later stages need (SI)."""

    name: str
    linkage: Literal["TP", "Z-bar"]
    operating_mass_kg: float
    full_scale_load_kg: float  # static tipping load at full turn = full scale of the metrics
    rated_payload_kg: float  # ISO 14397-1: 50 % of the full-turn static tipping load
    # boom (lumped with the tilt links, as physics.md's "boom + links")
    boom_length_m: float  # pivot -> bucket pin
    boom_mass_kg: float
    boom_cog_along_m: float  # CoG distance from the pivot along the pivot->pin line
    boom_cog_normal_m: float  # CoG offset normal to that line (+ = above it)
    boom_inertia_cog_kgm2: float  # about the boom's own CoG
    boom_angle_min_rad: float
    boom_angle_max_rad: float
    # bucket and payload, in the bucket frame: origin at the bucket pin, axes aligned with
    # the frame's axes when the bucket angle is zero (bucket floor level, carry position)
    bucket_mass_kg: float
    bucket_cog_m: tuple[float, float]
    bucket_inertia_cog_kgm2: float
    bucket_capacity_m3: float
    payload_cog_m: tuple[float, float]  # CoG of an evenly spread (heaped) load
    payload_cog_spread_m: float  # how far a front/back-loaded distribution moves the CoG along x
    tilt_levelling_gain: float  # d(bucket angle)/d(boom angle) with the tilt cylinder locked
    # lift cylinders
    n_lift_cylinders: int
    lift_bore_m: float
    lift_rod_m: float
    lift_frame_mount_m: tuple[float, float]  # (x, z) in frame coordinates
    lift_boom_mount_m: tuple[float, float]  # (along, normal) in boom coordinates
    lift_retracted_length_m: float  # pin-to-pin
    lift_stroke_m: float
    hose_length_m: float
    hose_inner_diameter_m: float
    # hydraulics
    pump_flow_max_m3_s: float  # at high idle
    relief_pressure_pa: float  # boom-raise port relief
    bss_gas_volume_m3: float  # gas volume at the loaded operating point
    bss_precharge_pa: float
    bss_restrictor_coeff_pa_s2_m6: float  # restrictor dp = k * Q * |Q|
    low_idle_rpm: float
    high_idle_rpm: float
    # chassis (pitch and heave on the tyres; no axle suspension)
    wheelbase_m: float
    front_axle_x_m: float  # from the boom pivot (negative = behind it)
    machine_cog_x_m: float  # machine without the lift linkage, bucket and payload
    machine_cog_z_m: float
    machine_pitch_inertia_kgm2: float  # about its own CoG
    front_tyre_stiffness_n_m: float  # both front tyres together
    rear_tyre_stiffness_n_m: float
    tyre_damping_ratio: float
    sources: dict[str, Source] = field(default_factory=dict, compare=False, repr=False)

    @property
    def lift_head_area_m2(self) -> float:
        """Piston area of one lift cylinder (head side)."""
        import math

        return math.pi * self.lift_bore_m**2 / 4.0

    @property
    def lift_rod_area_m2(self) -> float:
        """Annulus area of one lift cylinder (rod side)."""
        import math

        return math.pi * (self.lift_bore_m**2 - self.lift_rod_m**2) / 4.0


# --------------------------------------------------------------------------------------
# Design of the fleet
# --------------------------------------------------------------------------------------

GRAVITY_M_S2 = 9.81
GAS_POLYTROPIC_EXPONENT = 1.4  # physics.md: n ~ 1.4 for oscillation
BSS_DESIGN_DAMPING_RATIO = 0.12  # physics.md: 0.1-0.2, several visible cycles; friction included
BSS_MIN_RESTRICTOR_RATIO = 0.02  # the restrictor always adds some damping [L]
BSS_DESIGN_AMPLITUDE_RAD = math.radians(1.0)  # restrictor linearised at a +-1 deg oscillation
# Boom travel +-35 deg [L]: on the L120H class (2.9 m boom, pivot ~2 m up) the bucket pin runs
# from ~0.35 m (bucket on the ground) to ~3.7 m, and the lift cylinders' swept volume is one that
# physics.md's [H] 255 L/min pump fills in ~6 s, its 5-6.5 s full raise. (+-45 deg, the earlier
# guess, needed 328 L/min for that raise time: more than the pump delivers.)
BOOM_ANGLE_MIN_RAD = math.radians(-35.0)
BOOM_ANGLE_MAX_RAD = math.radians(35.0)
# boom CoG along the pivot->pin line, fraction of the boom length: plausible range [L]
BOOM_COG_ALONG_BOUNDS = (0.35, 0.55)
# bucket shape, in units of its depth d (back wall -> cutting edge) [L]
BUCKET_DEPTH_PER_CUBE_ROOT = 0.80  # d = 0.80 capacity^(1/3): ~1.25 m for a ~3.7 m3 bucket
BUCKET_PIN_BEHIND_WALL = 0.10  # boom pin bosses behind the back wall
BUCKET_PIN_ABOVE_FLOOR = 0.30  # ... and above the bucket floor
BUCKET_SPREAD_PER_DEPTH = 0.20  # front / back-loaded material moves the payload CoG by this
L120_PUMP_FLOW_L_MIN = 255.0  # physics.md: load-sensing pump of ~255 L/min, L120 class [H]
# physics.md: body pitch on the tyres ~1.2-2 Hz; design value for the geometric mean of the
# empty and rated-payload pitch frequencies (a heavy payload far ahead of the front axle lowers
# the loaded frequency by ~20 %, so designing at rated payload alone puts empty above 2 Hz)
PITCH_FREQUENCY_DESIGN_HZ = 1.6

# Lift-cylinder geometry shared by the whole fleet, in units of the level-boom moment arm r0.
# Found by a small grid search: r stays within 0.71..1.0 r0 over -45..+45 deg and the
# retracted pin-to-pin length exceeds the stroke by ~0.75 r0 (room for piston, gland, eyes).
_LIFT_BOOM_MOUNT_ALONG_PER_ARM = 2.95
_LIFT_FRAME_MOUNT_RADIUS_PER_ARM = 1.0
_LIFT_FRAME_MOUNT_ANGLE_RAD = math.radians(-76.0)  # below and slightly ahead of the pivot


@dataclass(frozen=True)
class _ClassAnchor:
    """One row of physics.md's linkage table (the four tabulated size classes)."""

    operating_mass_kg: float
    lift_bore_m: float
    lift_rod_m: float
    boom_length_m: float
    moment_arm_m: float
    bucket_mass_kg: float
    boom_mass_kg: float
    head_pressure_empty_pa: float
    head_pressure_full_pa: float
    bss_gas_volume_m3: float


_ANCHORS: dict[str, _ClassAnchor] = {
    "L60H": _ClassAnchor(11_500, 0.130, 0.070, 2.4, 0.45, 1_000, 1_500, 3.3e6, 9.8e6, 2.9e-3),
    "L120H": _ClassAnchor(20_000, 0.160, 0.090, 2.9, 0.55, 1_900, 2_800, 4.1e6, 11.5e6, 4.4e-3),
    "L220H": _ClassAnchor(32_000, 0.200, 0.100, 3.3, 0.65, 3_000, 4_500, 4.0e6, 11.5e6, 7.0e-3),
    "L350H": _ClassAnchor(50_000, 0.240, 0.120, 3.6, 0.75, 5_500, 7_500, 4.6e6, 11.1e6, 11.0e-3),
}

# model: (operating mass kg, full-turn static tipping load kg, linkage) -- physics.md fleet table
_FLEET_TABLE: dict[str, tuple[float, float, str]] = {
    "L60H": (11_500, 7_600, "TP"),
    "L90H": (15_000, 10_200, "TP"),
    "L120H": (20_000, 12_500, "TP"),
    "L150H": (25_000, 15_300, "Z-bar"),
    "L180H": (28_000, 17_800, "Z-bar"),
    "L220H": (32_000, 20_300, "Z-bar"),
    "L260H": (35_000, 22_500, "Z-bar"),
    "L350H": (50_000, 30_500, "Z-bar"),
}

_TABLE = "physics.md linkage table"


def _interpolate_anchor(
    name: str, operating_mass_kg: float
) -> tuple[_ClassAnchor, str, tuple[str, str, float] | None]:
    """The physics.md class row for a model; interpolated by operating mass if untabulated.

    Returns the row, a source text, and (lower class, upper class, weight) when interpolated.
    """
    if name in _ANCHORS:
        return _ANCHORS[name], f"{_TABLE}, {name} row", None
    names = list(_ANCHORS)
    masses = [_ANCHORS[n].operating_mass_kg for n in names]
    upper = next(i for i, m in enumerate(masses) if m > operating_mass_kg)
    lo, hi = _ANCHORS[names[upper - 1]], _ANCHORS[names[upper]]
    w = (operating_mass_kg - lo.operating_mass_kg) / (hi.operating_mass_kg - lo.operating_mass_kg)

    def lerp(a: float, b: float) -> float:
        return a + w * (b - a)

    def rnd(x: float, step: float) -> float:
        return round(round(x / step) * step, 6)

    anchor = _ClassAnchor(
        operating_mass_kg=operating_mass_kg,
        lift_bore_m=rnd(lerp(lo.lift_bore_m, hi.lift_bore_m), 0.005),
        lift_rod_m=rnd(lerp(lo.lift_rod_m, hi.lift_rod_m), 0.005),
        boom_length_m=rnd(lerp(lo.boom_length_m, hi.boom_length_m), 0.05),
        moment_arm_m=rnd(lerp(lo.moment_arm_m, hi.moment_arm_m), 0.01),
        bucket_mass_kg=rnd(lerp(lo.bucket_mass_kg, hi.bucket_mass_kg), 50),
        boom_mass_kg=rnd(lerp(lo.boom_mass_kg, hi.boom_mass_kg), 50),
        head_pressure_empty_pa=lerp(lo.head_pressure_empty_pa, hi.head_pressure_empty_pa),
        head_pressure_full_pa=lerp(lo.head_pressure_full_pa, hi.head_pressure_full_pa),
        bss_gas_volume_m3=rnd(lerp(lo.bss_gas_volume_m3, hi.bss_gas_volume_m3), 1e-4),
    )
    how = (
        f"{_TABLE}: interpolated by operating mass between {names[upper - 1]} and "
        f"{names[upper]} (w={w:.2f}), rounded"
    )
    return anchor, how, (names[upper - 1], names[upper], w)


def bucket_depth_m(capacity_m3: float) -> float:
    """Bucket depth d (back wall to cutting edge) from its capacity: d = k capacity^(1/3) [L].

    A bucket's cross-section scales with d^2 and its width with d, so capacity ~ d^3; k = 0.80
    gives ~1.0 m on the L60H class and ~1.25 m on the L120H class (width ~2.3 d, section ~0.9 d
    high), the proportions of general-purpose loader buckets.
    """
    return round(BUCKET_DEPTH_PER_CUBE_ROOT * capacity_m3 ** (1.0 / 3.0), 3)


def _lift_geometry(moment_arm_m: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """Frame and boom mounts of the lift cylinder for a given level-boom moment arm."""
    # scale the normalised shape so that the level-boom arm is exactly moment_arm_m
    frame = (
        _LIFT_FRAME_MOUNT_RADIUS_PER_ARM * math.cos(_LIFT_FRAME_MOUNT_ANGLE_RAD),
        _LIFT_FRAME_MOUNT_RADIUS_PER_ARM * math.sin(_LIFT_FRAME_MOUNT_ANGLE_RAD),
    )
    boom = (_LIFT_BOOM_MOUNT_ALONG_PER_ARM, 0.0)
    unit_arm = _moment_arm(frame, boom, 0.0)
    scale = moment_arm_m / unit_arm
    return (
        (round(frame[0] * scale, 4), round(frame[1] * scale, 4)),
        (round(boom[0] * scale, 4), round(boom[1] * scale, 4)),
    )


def _boom_to_frame(point: tuple[float, float], boom_angle_rad: float) -> tuple[float, float]:
    """A point given as (along, normal) in boom coordinates, in frame coordinates."""
    c, s = math.cos(boom_angle_rad), math.sin(boom_angle_rad)
    return (point[0] * c - point[1] * s, point[0] * s + point[1] * c)


def _moment_arm(
    frame_mount: tuple[float, float], boom_mount: tuple[float, float], boom_angle_rad: float
) -> float:
    """Lever of a pushing cylinder about the pivot (+ = extending raises the boom)."""
    bx, bz = _boom_to_frame(boom_mount, boom_angle_rad)
    fx, fz = frame_mount
    length = math.hypot(bx - fx, bz - fz)
    return (fx * bz - fz * bx) / length


def _cylinder_length(
    frame_mount: tuple[float, float], boom_mount: tuple[float, float], boom_angle_rad: float
) -> float:
    """Pin-to-pin length of the lift cylinder at a boom angle."""
    bx, bz = _boom_to_frame(boom_mount, boom_angle_rad)
    return math.hypot(bx - frame_mount[0], bz - frame_mount[1])


def _l120_swept_m3() -> float:
    """Swept head-side volume of the L120H class's two lift cylinders over the boom travel."""
    a = _ANCHORS["L120H"]
    frame_mount, boom_mount = _lift_geometry(a.moment_arm_m)
    stroke = _cylinder_length(frame_mount, boom_mount, BOOM_ANGLE_MAX_RAD) - _cylinder_length(
        frame_mount, boom_mount, BOOM_ANGLE_MIN_RAD
    )
    return 2 * math.pi * a.lift_bore_m**2 / 4.0 * stroke


def _build_machine(name: str) -> Machine:
    """Derive every figure of one model from physics.md's tables and the documented rules."""
    operating_mass_kg, full_scale_kg, linkage = _FLEET_TABLE[name]
    a, how, between = _interpolate_anchor(name, operating_mass_kg)
    src: dict[str, Source] = {}
    ref120 = _ANCHORS["L120H"]
    size = a.boom_length_m / ref120.boom_length_m  # linear size relative to the L120H class

    def put(field_name: str, text: str, confidence: Confidence) -> None:
        src[field_name] = Source(text, confidence)

    put("name", "thesis: one of the eight Volvo models in the data set", "H")
    put("linkage", "physics.md: Volvo uses TP on L60-L120, Z-bar on the large machines [H]", "H")
    put("operating_mass_kg", "physics.md fleet table, approximate operating weight", "M")
    if name == "L120H":
        put("full_scale_load_kg", "thesis: 1 % of full scale = +-125 kg on the L120H", "H")
        put("rated_payload_kg", "ISO 14397-1: 50 % of full-turn static tipping load [H]", "H")
    else:
        put(
            "full_scale_load_kg",
            "physics.md fleet table [L]: Volvo's model number tracks the turning lifting load",
            "L",
        )
        put("rated_payload_kg", "50 % of the [L] full-turn tipping load (ISO 14397-1 rule)", "L")
    rated_payload_kg = 0.5 * full_scale_kg

    n_cyl = 2
    put("n_lift_cylinders", "physics.md linkage table: 2 lift cylinders", "M")
    put("lift_bore_m", f"L: {how}", "L")
    put("lift_rod_m", f"L: {how}", "L")
    put("boom_length_m", f"L: {how} (pivot -> bucket pin)", "L")
    put("boom_mass_kg", f"L: {how} (boom + links)", "L")
    put("bucket_mass_kg", f"L: {how}", "L")

    # lift cylinder geometry
    frame_mount, boom_mount = _lift_geometry(a.moment_arm_m)
    retracted = _cylinder_length(frame_mount, boom_mount, BOOM_ANGLE_MIN_RAD)
    extended = _cylinder_length(frame_mount, boom_mount, BOOM_ANGLE_MAX_RAD)
    geo = (
        f"L: fleet-wide lift geometry scaled so the level-boom moment arm is "
        f"{a.moment_arm_m:.2f} m ({how}); arm stays >= 0.7 of it over -45..+45 deg"
    )
    put("lift_frame_mount_m", geo, "L")
    put("lift_boom_mount_m", geo, "L")
    put("lift_retracted_length_m", "L: pin-to-pin length at the lower boom stop (geometry)", "L")
    put("lift_stroke_m", "L: length change lower -> upper boom stop (geometry)", "L")
    travel = (
        "L: +-35 deg, 70 deg of travel: pin ~0.35 m to ~3.7 m above ground on the L120H class; "
        "a swept volume physics.md's 255 L/min pump fills in its 5-6.5 s full raise"
    )
    put("boom_angle_min_rad", f"{travel} (lower stop: bucket on the ground)", "L")
    put("boom_angle_max_rad", f"{travel} (upper stop)", "L")

    # tilt linkage: how the locked bucket turns with the boom (needed by the statics below)
    gain = 0.02 if linkage == "TP" else 0.20

    # bucket and payload (bucket frame: origin at the pin, bucket floor level)
    density_t_m3, fill_factor = 1.7, 1.0
    capacity_m3 = round(rated_payload_kg / (1_000 * density_t_m3 * fill_factor), 1)
    put(
        "bucket_capacity_m3",
        "L: rated payload / (1.7 t/m3 gravel x fill factor 1.0), physics.md 1.5-1.9 t/m3, 0.75-1.1",
        "L",
    )
    depth = bucket_depth_m(capacity_m3)
    shape = (
        f"bucket depth d = {BUCKET_DEPTH_PER_CUBE_ROOT} x capacity^(1/3) = {depth:.2f} m "
        f"(back wall -> cutting edge; pin {BUCKET_PIN_BEHIND_WALL} d behind the back wall, "
        f"{BUCKET_PIN_ABOVE_FLOOR} d above the floor)"
    )
    bucket_cog = (round(0.42 * depth, 3), round(-0.02 * depth, 3))
    put(
        "bucket_cog_m",
        f"L: {shape}; shell CoG 0.42 d ahead of and 0.02 d below the pin: plate-weighted "
        "mean of back wall, floor, cutting edge, side plates, pin brackets and spill guard",
        "L",
    )
    bucket_k_m = 0.40 * depth
    bucket_inertia = round(a.bucket_mass_kg * bucket_k_m**2, 0)
    put(
        "bucket_inertia_cog_kgm2",
        f"L: radius of gyration 0.40 d ({bucket_k_m:.2f} m): open shell ~1.1 d x 0.9 d",
        "L",
    )
    payload_cog = (round(0.50 * depth, 3), round(0.10 * depth, 3))
    put(
        "payload_cog_m",
        f"L: evenly spread heaped load in the bucket: 0.50 d ahead of the pin (0.40 d ahead of "
        f"the back wall) and 0.40 d above the floor (0.10 d above the pin); {shape}. Physical "
        "CoG: the tilt linkage's share of the load moment enters through tilt_levelling_gain "
        "(virtual work), not through a shifted CoG",
        "L",
    )
    spread = round(BUCKET_SPREAD_PER_DEPTH * depth, 3)
    put(
        "payload_cog_spread_m",
        f"L: {BUCKET_SPREAD_PER_DEPTH} d: material at the cutting edge / back wall moves the CoG "
        "by up to +-0.2 d along x (scenarios' +-0.6..1.0 x spread keeps it 0.3..0.7 d ahead of "
        "the pin, inside the bucket)",
        "L",
    )

    head_area_m2 = n_cyl * math.pi * a.lift_bore_m**2 / 4.0

    def head_pressure_pa(boom_cog_m: float, payload_kg: float) -> float:
        """Virtual-work level-boom head pressure (rod at 0 gauge) for a trial boom CoG."""
        moment_kgm = (
            a.boom_mass_kg * boom_cog_m
            + a.bucket_mass_kg * (a.boom_length_m + gain * bucket_cog[0])
            + payload_kg * (a.boom_length_m + gain * payload_cog[0])
        )
        return GRAVITY_M_S2 * moment_kgm / (a.moment_arm_m * head_area_m2)

    # boom CoG along the pivot->pin line: one free figure for two reference pressures. The
    # tabulated classes take the CoG that makes the empty and rated-payload errors equal and
    # opposite (minimax of the relative error), clipped to BOOM_COG_ALONG_BOUNDS; untabulated
    # models interpolate the neighbours' CoG / L, so that rounding cannot push it to odd places
    lo_frac, hi_frac = BOOM_COG_ALONG_BOUNDS
    if between is None:
        e_ref, f_ref = a.head_pressure_empty_pa, a.head_pressure_full_pa
        delta_pa = head_pressure_pa(0.0, rated_payload_kg) - head_pressure_pa(0.0, 0.0)
        empty_target_pa = (2.0 - delta_pa / f_ref) / (1.0 / e_ref + 1.0 / f_ref)
        per_m = head_pressure_pa(1.0, 0.0) - head_pressure_pa(0.0, 0.0)
        along = (empty_target_pa - head_pressure_pa(0.0, 0.0)) / per_m
        clipped = min(max(along, lo_frac * a.boom_length_m), hi_frac * a.boom_length_m)
        boom_cog_along = round(clipped, 3)
        text = (
            "L: chosen so the virtual-work level-boom head pressures (rod 0 gauge) deviate "
            "from physics.md's empty / full values by equal and opposite fractions"
        )
        if clipped != along:
            text += (
                f", clipped to {lo_frac if along < clipped else hi_frac} L (plausible "
                f"{lo_frac}-{hi_frac} L; unclipped {along / a.boom_length_m:.2f} L): physics.md's "
                "full - empty difference is smaller than its masses and geometry give"
            )
        put("boom_cog_along_m", text + "; not at mid-length", "L")
    else:
        lo, hi, w = between
        frac_lo = FLEET_DESIGN[lo].boom_cog_along_m / FLEET_DESIGN[lo].boom_length_m
        frac_hi = FLEET_DESIGN[hi].boom_cog_along_m / FLEET_DESIGN[hi].boom_length_m
        boom_cog_along = round((frac_lo + w * (frac_hi - frac_lo)) * a.boom_length_m, 3)
        put(
            "boom_cog_along_m",
            f"L: CoG/L interpolated between {lo} and {hi} (there fitted to physics.md's "
            "empty / full head pressures); not at mid-length",
            "L",
        )
    boom_cog_normal = round(0.08 * a.boom_length_m, 3)
    put(
        "boom_cog_normal_m",
        "L: 0.08 L above the pivot-pin line (curved boom, cross tube); no effect on the "
        "level-boom statics",
        "L",
    )
    boom_k_m = 0.46 * a.boom_length_m
    boom_inertia = round(a.boom_mass_kg * boom_k_m**2, -1)
    put(
        "boom_inertia_cog_kgm2",
        "L: radius of gyration 0.46 L, from the Chrono model (994 kg, 1919 kg m2: k = 1.39 m "
        "on a ~3 m boom [M]); a uniform rod would give 0.29 L",
        "L",
    )

    if linkage == "TP":
        put(
            "tilt_levelling_gain",
            "L: TP linkage gives near-parallel lift (physics.md: payload CoG nearly constant "
            "over boom angle); small residual 0.02",
            "L",
        )
    else:
        put(
            "tilt_levelling_gain",
            "L: Z-bar with frame-mounted tilt cylinder only partly compensates the boom "
            "rotation: locked, the bucket rolls back by ~0.2 of the boom rotation "
            "(+ = rollback, same sense as the boom angle); physics.md: CoG not constant",
            "L",
        )

    # hoses
    hose_length = round(3.0 * size, 2)
    hose_id = round(0.0254 * (a.lift_bore_m / ref120.lift_bore_m), 4)
    put("hose_length_m", "L: physics.md's 3 m sensor hose on the L120H class, x size", "L")
    put("hose_inner_diameter_m", "L: 1 inch on the L120H class (physics.md), x bore ratio", "L")

    # hydraulics
    # the lift circuit: the L120H class has physics.md's [H] pump; the others are sized for the
    # same full-raise time (swept volume ratio), as spec sheets show similar cycle times across
    # sizes [L] (an operating-mass ratio gave 5.6-7.4 s, the large machines out of physics.md)
    swept_m3 = head_area_m2 * (extended - retracted)
    if name == "L120H":
        put("pump_flow_max_m3_s", "physics.md: ~255 L/min load-sensing pump, L120 class [H]", "H")
        pump_flow = L120_PUMP_FLOW_L_MIN / 60_000.0
    else:
        put(
            "pump_flow_max_m3_s",
            "L: physics.md's 255 L/min (L120 class [H]) x the ratio of the lift cylinders' swept "
            "volumes: the same full-raise time as the L120H",
            "L",
        )
        pump_flow = round(L120_PUMP_FLOW_L_MIN * swept_m3 / _l120_swept_m3(), 0) / 60_000.0
    put("relief_pressure_pa", "physics.md: boom-raise port relief up to ~34 MPa [H]", "H")
    if operating_mass_kg < 18_000:
        low_idle, high_idle = 750.0, 2_000.0
    elif operating_mass_kg < 30_000:
        low_idle, high_idle = 700.0, 1_900.0
    else:
        low_idle, high_idle = 700.0, 1_800.0
    put("low_idle_rpm", "L: physics.md ~700 rpm; small machines a little higher", "L")
    put("high_idle_rpm", "L: physics.md ~1800-2000 rpm; larger engines run slower", "L")

    # boom suspension: gas at the rated-payload operating point, precharge below empty
    put(
        "bss_gas_volume_m3",
        f"L: physics.md gives 2.9/4.4/7/11 L for a 1.25 s period; {how}; re-checked with "
        "the virtual-work boom-mode inertia: level-boom estimate 1.29-1.32 s at rated payload",
        "L",
    )
    precharge = round(0.75 * head_pressure_pa(boom_cog_along, 0.0), -4)
    put(
        "bss_precharge_pa",
        "L: 0.75 x the empty-bucket level-boom static head pressure (gas spring active empty)",
        "L",
    )

    # chassis
    wheelbase = round(3.2 * size, 2)
    put("wheelbase_m", "L: 3.2 m on the L120H class (typical 20 t loader), x size", "L")
    front_axle_x = round(0.28 * a.boom_length_m, 3)
    put("front_axle_x_m", "L: front axle 0.28 L ahead of the boom pivot (tower behind wheels)", "L")
    machine_cog_z = round(-0.35 * a.boom_length_m, 3)
    put("machine_cog_z_m", "L: 0.35 L below the boom pivot (~1.2 m above ground on L120H)", "L")
    body_mass = operating_mass_kg - a.boom_mass_kg - a.bucket_mass_kg
    # body CoG from the straight-ahead tipping load = 1.15 x full-turn (articulation ~13 % loss)
    straight_tipping_kg = 1.15 * full_scale_kg
    # rigid-machine statics: the actual (horizontal) CoG positions, linkage forces are internal
    tipping_moment_kgm = (
        straight_tipping_kg * (a.boom_length_m + payload_cog[0] - front_axle_x)
        + a.boom_mass_kg * (boom_cog_along - front_axle_x)
        + a.bucket_mass_kg * (a.boom_length_m + bucket_cog[0] - front_axle_x)
    )
    machine_cog_x = round(front_axle_x - tipping_moment_kgm / body_mass, 3)
    put(
        "machine_cog_x_m",
        "L: chosen so the straight-ahead static tipping load about the front axle (boom "
        "level, payload at its CoG in the bucket) is 1.15 x the full-turn value",
        "L",
    )
    pitch_k_m = 0.55 * wheelbase
    machine_pitch_inertia = round(body_mass * pitch_k_m**2, -2)
    put(
        "machine_pitch_inertia_kgm2",
        "L: radius of gyration 0.55 x wheelbase (engine, counterweight)",
        "L",
    )
    tyre_damping = 0.08
    put("tyre_damping_ratio", "L: 0.08, typical of large pneumatic tyres (5-10 %)", "L")

    lift_rod_m = a.lift_rod_m
    machine = Machine(
        name=name,
        linkage=linkage,  # type: ignore[arg-type]
        operating_mass_kg=float(operating_mass_kg),
        full_scale_load_kg=float(full_scale_kg),
        rated_payload_kg=float(rated_payload_kg),
        boom_length_m=a.boom_length_m,
        boom_mass_kg=float(a.boom_mass_kg),
        boom_cog_along_m=boom_cog_along,
        boom_cog_normal_m=boom_cog_normal,
        boom_inertia_cog_kgm2=float(boom_inertia),
        boom_angle_min_rad=BOOM_ANGLE_MIN_RAD,
        boom_angle_max_rad=BOOM_ANGLE_MAX_RAD,
        bucket_mass_kg=float(a.bucket_mass_kg),
        bucket_cog_m=bucket_cog,
        bucket_inertia_cog_kgm2=float(bucket_inertia),
        bucket_capacity_m3=capacity_m3,
        payload_cog_m=payload_cog,
        payload_cog_spread_m=spread,
        tilt_levelling_gain=gain,
        n_lift_cylinders=n_cyl,
        lift_bore_m=a.lift_bore_m,
        lift_rod_m=lift_rod_m,
        lift_frame_mount_m=frame_mount,
        lift_boom_mount_m=boom_mount,
        lift_retracted_length_m=round(retracted, 4),
        lift_stroke_m=round(extended - retracted, 4),
        hose_length_m=hose_length,
        hose_inner_diameter_m=hose_id,
        pump_flow_max_m3_s=pump_flow,
        relief_pressure_pa=34.0e6,
        bss_gas_volume_m3=a.bss_gas_volume_m3,
        bss_precharge_pa=precharge,
        bss_restrictor_coeff_pa_s2_m6=1.0,  # replaced below once the inertia is known
        low_idle_rpm=low_idle,
        high_idle_rpm=high_idle,
        wheelbase_m=wheelbase,
        front_axle_x_m=front_axle_x,
        machine_cog_x_m=machine_cog_x,
        machine_cog_z_m=machine_cog_z,
        machine_pitch_inertia_kgm2=float(machine_pitch_inertia),
        front_tyre_stiffness_n_m=1.0,  # replaced below
        rear_tyre_stiffness_n_m=1.0,
        tyre_damping_ratio=tyre_damping,
        sources=src,
    )

    # restrictor: the boom mode's damping ratio at a +-1 deg oscillation with the rated payload
    # is BSS_DESIGN_DAMPING_RATIO, friction included: the restrictor adds what the seals and pins
    # (describing function of their Coulomb level, lib.sim.friction) do not
    stiffness, inertia = _bss_stiffness_and_inertia(machine, rated_payload_kg)
    omega = math.sqrt(stiffness / inertia)
    critical_nms = 2.0 * math.sqrt(stiffness * inertia)
    zeta_friction = bss_friction_damping_ratio(machine)
    zeta_restrictor = max(BSS_DESIGN_DAMPING_RATIO - zeta_friction, BSS_MIN_RESTRICTOR_RATIO)
    damping_nms = zeta_restrictor * critical_nms
    displacement_m3_rad = head_area_m2 * a.moment_arm_m
    linear_resistance = damping_nms / displacement_m3_rad**2
    flow_amplitude = displacement_m3_rad * omega * BSS_DESIGN_AMPLITUDE_RAD
    # describing function of dp = k Q|Q|: equivalent linear R = 8/(3 pi) k Q_amp
    restrictor = float(f"{linear_resistance * 3.0 * math.pi / (8.0 * flow_amplitude):.3g}")
    put(
        "bss_restrictor_coeff_pa_s2_m6",
        f"L: the boom mode's damping ratio {BSS_DESIGN_DAMPING_RATIO} (physics.md 0.1-0.2, "
        f"several visible cycles) at a +-1 deg oscillation with the rated payload, friction "
        f"included: seals and pins give {zeta_friction:.3f}, the restrictor (k Q|Q| linearised by "
        f"its describing function) {zeta_restrictor:.3f}",
        "L",
    )
    # tyres: equal front/rear stiffness giving the design pitch frequency (geometric mean of
    # empty and rated payload; f ~ sqrt(k) for both)
    unit = replace(machine, front_tyre_stiffness_n_m=1.0, rear_tyre_stiffness_n_m=1.0)
    unit_freq = math.sqrt(
        body_pitch_frequency_hz(unit, 0.0) * body_pitch_frequency_hz(unit, rated_payload_kg)
    )
    tyre_k = float(f"{(PITCH_FREQUENCY_DESIGN_HZ / unit_freq) ** 2:.3g}")
    tyre_text = (
        "L: both tyres of the axle; same tyre size front and rear, stiffness chosen so the "
        f"geometric mean of the empty and rated-payload body pitch frequencies on the tyres is "
        f"{PITCH_FREQUENCY_DESIGN_HZ} Hz (physics.md 1.2-2 Hz)"
    )
    put("front_tyre_stiffness_n_m", tyre_text, "L")
    put("rear_tyre_stiffness_n_m", tyre_text, "L")
    return replace(
        machine,
        bss_restrictor_coeff_pa_s2_m6=restrictor,
        front_tyre_stiffness_n_m=tyre_k,
        rear_tyre_stiffness_n_m=tyre_k,
        sources=src,
    )


# --------------------------------------------------------------------------------------
# Independent statics and small-signal estimates (used to design and to check the fleet)
# --------------------------------------------------------------------------------------


def lift_moment_arm_m(machine: Machine, boom_angle_rad: float) -> float:
    """Lever of the lift-cylinder force about the boom pivot (+ = pushing raises the boom)."""
    return _moment_arm(machine.lift_frame_mount_m, machine.lift_boom_mount_m, boom_angle_rad)


def lift_cylinder_length_m(machine: Machine, boom_angle_rad: float) -> float:
    """Pin-to-pin length of a lift cylinder at a boom angle (frame-mount to boom-mount)."""
    return _cylinder_length(machine.lift_frame_mount_m, machine.lift_boom_mount_m, boom_angle_rad)


def _level_boom_points(machine: Machine) -> dict[str, tuple[float, float]]:
    """Frame coordinates of the boom, bucket and heaped-payload CoGs at level boom, bucket 0."""
    pin_x = machine.boom_length_m
    return {
        "boom": (machine.boom_cog_along_m, machine.boom_cog_normal_m),
        "bucket": (pin_x + machine.bucket_cog_m[0], machine.bucket_cog_m[1]),
        "payload": (pin_x + machine.payload_cog_m[0], machine.payload_cog_m[1]),
    }


def _load_bodies(machine: Machine, payload_kg: float) -> list[tuple[float, float, float, float]]:
    """Bucket and payload as (mass, x, z, own inertia), x/z in the bucket frame (pin origin).

    The payload's own inertia is that of a uniform cube of the bucket's capacity, m a^2 / 6.
    """
    payload_inertia = payload_kg * machine.bucket_capacity_m3 ** (2.0 / 3.0) / 6.0
    return [
        (machine.bucket_mass_kg, *machine.bucket_cog_m, machine.bucket_inertia_cog_kgm2),
        (payload_kg, *machine.payload_cog_m, payload_inertia),
    ]


def level_boom_gravity_moment_nm(machine: Machine, payload_kg: float) -> float:
    """Gravity moment the lift cylinders hold at level boom, by virtual work (tilt locked).

    With the tilt cylinder locked the bucket turns by G = tilt_levelling_gain per radian of
    boom, so a bucket-frame point c moves up by (L + G c_x) per radian at level boom: the
    cylinders see the bucket and payload weights at the lever x_pin + G (x_cog - x_pin); the
    tilt linkage carries the rest of the load moment to the frame. The boom (+ links) acts at
    its CoG's horizontal distance from the pivot.
    """
    if payload_kg < 0:
        raise ValueError(f"payload_kg must be >= 0, got {payload_kg}")
    pin_x, gain = machine.boom_length_m, machine.tilt_levelling_gain
    moment_kgm = machine.boom_mass_kg * machine.boom_cog_along_m
    for mass, x, _z, _j in _load_bodies(machine, payload_kg):
        moment_kgm += mass * (pin_x + gain * x)
    return GRAVITY_M_S2 * moment_kgm


def level_boom_static_head_pressure_pa(
    machine: Machine, payload_kg: float, rod_pressure_pa: float = 0.0
) -> float:
    """Head-side (chamber) pressure holding the boom level at rest, machine level, bucket 0.

    Virtual work at a locked tilt cylinder (``level_boom_gravity_moment_nm``, the simulator's
    linkage model) equals the net force of the n lift cylinders, n (p_head A_head - p_rod
    A_rod), times the level-boom moment arm from the mount geometry. No friction; the rod
    side (0 gauge at rest in the simulator) pushes down through the annulus area.
    """
    moment_nm = level_boom_gravity_moment_nm(machine, payload_kg)
    force_n = moment_nm / lift_moment_arm_m(machine, 0.0)
    n = machine.n_lift_cylinders
    return (force_n + n * rod_pressure_pa * machine.lift_rod_area_m2) / (
        n * machine.lift_head_area_m2
    )


def boom_inertia_about_pivot_kgm2(machine: Machine, payload_kg: float) -> float:
    """Inertia of the boom mode about the pivot at level boom, tilt cylinder locked (kg m2).

    Kinetic energy per boom rate^2: the boom rotates about the pivot; bucket and payload ride
    on the pin (velocity L) and turn at G x the boom rate, so a body of mass m at c (bucket
    frame) with own inertia J adds m (L^2 + 2 G L c_x + G^2 |c|^2) + G^2 J. For a near-parallel
    TP linkage (G ~ 0) the load counts as a mass at the pin.
    """
    pin_x, gain = machine.boom_length_m, machine.tilt_levelling_gain
    along, normal = machine.boom_cog_along_m, machine.boom_cog_normal_m
    inertia = machine.boom_inertia_cog_kgm2 + machine.boom_mass_kg * (along**2 + normal**2)
    for mass, x, z, own in _load_bodies(machine, payload_kg):
        inertia += mass * (pin_x**2 + 2.0 * gain * pin_x * x + gain**2 * (x**2 + z**2))
        inertia += gain**2 * own
    return inertia


def _bss_stiffness_and_inertia(machine: Machine, payload_kg: float) -> tuple[float, float]:
    """Gas-spring rotational stiffness (N m/rad) and boom inertia (kg m2) at level boom."""
    head_pa = level_boom_static_head_pressure_pa(machine, payload_kg)
    if head_pa <= machine.bss_precharge_pa:
        raise ValueError(
            f"{machine.name}: static head pressure {head_pa / 1e6:.2f} MPa is below the BSS "
            f"precharge {machine.bss_precharge_pa / 1e6:.2f} MPa: the accumulator is bottomed"
        )
    # fixed gas charge, slow (isothermal) equalisation from the rated-payload operating point
    rated_head_pa = level_boom_static_head_pressure_pa(machine, machine.rated_payload_kg)
    gas_volume_m3 = machine.bss_gas_volume_m3 * rated_head_pa / head_pa
    area_m2 = machine.n_lift_cylinders * machine.lift_head_area_m2
    arm_m = lift_moment_arm_m(machine, 0.0)
    stiffness = GAS_POLYTROPIC_EXPONENT * head_pa * area_m2**2 * arm_m**2 / gas_volume_m3
    return stiffness, boom_inertia_about_pivot_kgm2(machine, payload_kg)


def bss_friction_damping_ratio(
    machine: Machine,
    payload_kg: float | None = None,
    amplitude_rad: float = BSS_DESIGN_AMPLITUDE_RAD,
) -> float:
    """Damping ratio the seal and pin friction give the boom-suspension mode at level boom,
    rod side vented, in a harmonic oscillation of ``amplitude_rad`` (describing function)."""
    payload_kg = machine.rated_payload_kg if payload_kg is None else payload_kg
    stiffness, inertia = _bss_stiffness_and_inertia(machine, payload_kg)
    head_pa = level_boom_static_head_pressure_pa(machine, payload_kg)
    arm_m = lift_moment_arm_m(machine, 0.0)
    n = machine.n_lift_cylinders
    area_m2 = n * machine.lift_head_area_m2
    coulomb_n = float(
        friction.coulomb_force_n(n, head_pa * area_m2, 0.0, head_pa * area_m2 * arm_m, arm_m)
    )
    omega = math.sqrt(stiffness / inertia)
    piston_nsm = friction.equivalent_damping_n_s_m(coulomb_n, amplitude_rad * arm_m, omega, n)
    return piston_nsm * arm_m**2 / (2.0 * math.sqrt(stiffness * inertia))


def bss_period_estimate_s(machine: Machine, payload_kg: float) -> float:
    """Undamped boom-on-accumulator period, physics.md's K = n p A^2 r^2 / V and w^2 = K / J.

    p is the level-boom static head pressure (rod side vented), A the total head area, r the
    level-boom arm, V the gas volume at p (fixed charge), J the boom+bucket+payload inertia.
    """
    stiffness, inertia = _bss_stiffness_and_inertia(machine, payload_kg)
    return 2.0 * math.pi / math.sqrt(stiffness / inertia)


def body_pitch_frequency_hz(machine: Machine, payload_kg: float) -> float:
    """Uncoupled pitch frequency of the whole machine on its tyres (boom level and locked).

    Pitch about the combined CoG: stiffness k_f a^2 + k_r b^2 with a, b the horizontal
    distances from the combined CoG to the axles; inertia of body, linkage, bucket and payload.
    """
    body_mass = machine.operating_mass_kg - machine.boom_mass_kg - machine.bucket_mass_kg
    pts = _level_boom_points(machine)
    parts = [
        (
            body_mass,
            (machine.machine_cog_x_m, machine.machine_cog_z_m),
            machine.machine_pitch_inertia_kgm2,
        ),
        (machine.boom_mass_kg, pts["boom"], machine.boom_inertia_cog_kgm2),
        (machine.bucket_mass_kg, pts["bucket"], machine.bucket_inertia_cog_kgm2),
        (payload_kg, pts["payload"], 0.0),
    ]
    total = sum(m for m, _, _ in parts)
    cx = sum(m * p[0] for m, p, _ in parts) / total
    cz = sum(m * p[1] for m, p, _ in parts) / total
    inertia = sum(i + m * ((p[0] - cx) ** 2 + (p[1] - cz) ** 2) for m, p, i in parts)
    front = machine.front_axle_x_m - cx
    rear = machine.front_axle_x_m - machine.wheelbase_m - cx
    stiffness = (
        machine.front_tyre_stiffness_n_m * front**2 + machine.rear_tyre_stiffness_n_m * rear**2
    )
    return math.sqrt(stiffness / inertia) / (2.0 * math.pi)


# --------------------------------------------------------------------------------------
# The fleet and its tables
# --------------------------------------------------------------------------------------

# tabulated classes first: the untabulated models interpolate their derived CoG fractions
FLEET_DESIGN: dict[str, Machine] = {}
for _name in _ANCHORS:
    FLEET_DESIGN[_name] = _build_machine(_name)
for _name in _FLEET_TABLE:
    if _name not in FLEET_DESIGN:
        FLEET_DESIGN[_name] = _build_machine(_name)

FLEET: dict[str, Machine] = {name: FLEET_DESIGN[name] for name in _FLEET_TABLE}


def get_machine(name: str) -> Machine:
    """The fleet machine of that model name (exact, e.g. ``"L120H"``)."""
    try:
        return FLEET[name]
    except KeyError:
        raise ValueError(f"unknown machine {name!r}; known machines: {', '.join(FLEET)}") from None


_TABLE_FIELDS = (
    "operating_mass_kg",
    "full_scale_load_kg",
    "rated_payload_kg",
    "boom_length_m",
    "lift_bore_m",
    "lift_rod_m",
    "bucket_mass_kg",
    "boom_mass_kg",
    "bucket_capacity_m3",
    "bss_gas_volume_m3",
    "pump_flow_max_m3_s",
)


def fleet_table() -> pd.DataFrame:
    """One row per machine: key figures, their confidence, and derived static checks."""
    rows = []
    for m in FLEET.values():
        row: dict[str, object] = {"name": m.name, "linkage": m.linkage}
        for f in _TABLE_FIELDS:
            row[f] = getattr(m, f)
            row[f"{f}_confidence"] = m.sources[f].confidence
        row["moment_arm_level_m"] = lift_moment_arm_m(m, 0.0)
        row["head_pressure_empty_mpa"] = level_boom_static_head_pressure_pa(m, 0.0) / 1e6
        row["head_pressure_rated_mpa"] = (
            level_boom_static_head_pressure_pa(m, m.rated_payload_kg) / 1e6
        )
        row["bss_period_rated_s"] = bss_period_estimate_s(m, m.rated_payload_kg)
        row["pitch_frequency_rated_hz"] = body_pitch_frequency_hz(m, m.rated_payload_kg)
        rows.append(row)
    return pd.DataFrame(rows).set_index("name")


def sources_table(name: str) -> pd.DataFrame:
    """Every figure of one machine with its value, confidence and source text."""
    m = get_machine(name)
    rows = [
        {
            "field": f.name,
            "value": getattr(m, f.name),
            "confidence": m.sources[f.name].confidence,
            "source": m.sources[f.name].text,
        }
        for f in fields(m)
        if f.name != "sources"
    ]
    return pd.DataFrame(rows)


def reference_static_head_pressure_mpa(name: str) -> dict[str, float | bool]:
    """physics.md's static head pressure (empty / full, MPa); interpolated if untabulated."""
    machine = get_machine(name)
    anchor, _, interpolated = _interpolate_anchor(name, machine.operating_mass_kg)
    return {
        "empty": anchor.head_pressure_empty_pa / 1e6,
        "full": anchor.head_pressure_full_pa / 1e6,
        "tabulated": interpolated is None,
    }
