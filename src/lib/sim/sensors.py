"""The thesis's sensor suite (section 3.5): truth signals -> per-sensor sample streams.

The simulator (``lib.sim.dynamics.simulate_truth``) gives noise-free SI signals on a fine grid
(500 Hz by default). This module turns them into what the machine's sensors put on the CAN
bus: two hose pressure transducers (head = positive, rod = negative side of one lift cylinder)
and three identical J1939 IMUs (body, boom, tilt linkage), plus the engine ECU's traffic that a
decoder must ignore. Figures from ``docs/physics.md`` "Sensors" ([H] public
source, [L] estimate); they are the defaults of the config dataclasses below.

Modelling choices (documented because downstream stages see their fingerprints):

* **Sensor internal rate.** Each sensor works on the truth grid (its MEMS/ADC rate); at each
  of its own output instants (100 Hz default) it sends its latest internal result
  (sample-and-hold, so up to one internal step stale). White noise is specified as a
  density and generated at the internal rate, so its level after the sensor's filter follows
  the filter's noise bandwidth, as on a real part.
* **Clock and bus timing.** Every sensor has its own clock: a phase (uniform over one output
  period) and a rate error (ppm). A sample leaves the sensor after a fixed processing latency
  plus a random jitter (uniform 0.1-1 ms by default). Each frame is lost with probability
  ``frame_loss_rate``. Bus serialisation (frames cannot overlap) is done in ``lib.sim.encoding``.
* **Accelerometer = specific force.** The accelerometer reads kinematic acceleration minus
  gravity, in sensor axes: at rest and pitched nose-up by theta the longitudinal channel
  reads ``+g sin(theta)``. So the body IMU's longitudinal acceleration is
  ``a_x + g sin(pitch + mount bias)`` - as a real one - and not the kinematic ``a_x``.
* **Angle = fused IMU (complementary filter).** The angle output blends the accelerometer
  tilt ``atan2(f_x, hypot(f_y, f_z))`` (low-passed with ``fusion_tau_s``) with the integrated
  gyro (high-passed). Linear acceleration therefore contaminates the angle only at periods
  longer than ``fusion_tau_s``: a sustained ``a_x`` gives the full ``atan(a_x/g)`` error, a
  short bump little. ``fusion_tau_s = 0`` gives a pure accelerometer inclinometer
  (the full ``atan(a/g)`` at every frequency). Gyro bias leaks into the angle as
  ``bias * fusion_tau_s``.
* **Sensor axes.** Body IMU: body axes (truth ``body_accel_x/z``). Boom IMU: x along the
  pivot->pin line (its pitch is ``boom_angle_abs_rad``), z normal to it, so the truth's
  tangential acceleration acts along z (contaminating the angle by about
  ``-sin(angle) a_t / g``); the centripetal/along-line part is read from the optional key
  ``boom_imu_accel_along_m_s2`` (zero if absent). Tilt IMU: optional keys
  ``tilt_imu_accel_x_m_s2`` / ``tilt_imu_accel_z_m_s2`` (zero if absent). All IMUs see the
  body roll (``body_roll_rad``, zero if absent) and no yaw.
* **Gyro = inertial rate.** The IMU's pitch rate is the time derivative of its absolute
  angle: given for the body (``body_pitch_rate_rad_s``), differentiated from
  ``boom_angle_abs_rad`` / ``bucket_angle_abs_rad`` otherwise (``boom_rate_rad_s`` may be
  relative to the frame, so it is not used).
* **Sensor filter.** A first-order low-pass (``filter_tau_s``, configurable 10-100 ms [H])
  on angle, rate and acceleration outputs; the angular acceleration is computed on the sensor
  as the backward difference of its filtered gyro between consecutive output samples.
* **Pressure transducer.** Rise-time first-order lag (tau = rise time / 2.2), offset and gain
  error (accuracy class), a bow-shaped non-linearity, zero drift with oil temperature, slow
  repeatability wander, a play-type hysteresis on the sampled output, then white electronic
  noise (0.2 bar per sample) and output saturation. Offset, gain, non-linearity, hysteresis and
  the drift coefficient belong to the installed transducer: with an installation seed they are
  the same in every session of a machine (``INSTALLATION_FIELDS``), as is an IMU's mounting.

Units: the streams carry the DBC's physical units (deg, deg/s, deg/s^2, m/s^2, kPa, degC,
rpm) so that ``lib.sim.encoding`` only quantises; names say so.
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit
from scipy.signal import lfilter

G_M_S2 = 9.80665
UG_TO_M_S2 = G_M_S2 * 1e-6
BAR_PA = 1e5

BODY_IMU = "body_imu"
BOOM_IMU = "boom_imu"
TILT_IMU = "tilt_imu"
HEAD_PRESSURE = "head_pressure"
ROD_PRESSURE = "rod_pressure"
ENGINE_ECU = "engine_ecu"
IMUS = (BODY_IMU, BOOM_IMU, TILT_IMU)
PRESSURES = (HEAD_PRESSURE, ROD_PRESSURE)

# Message kinds each source transmits (DBC names are built from these in ``lib.sim.encoding``).
SSI2, ARI, ACCS, ANGACC, HYDP, EEC1, ET1 = "SSI2", "ARI", "ACCS", "ANGACC", "HYDP", "EEC1", "ET1"
IMU_KINDS = (SSI2, ARI, ACCS, ANGACC)


# --------------------------------------------------------------------------- configuration


@dataclass(frozen=True)
class BusConfig:
    """Sensor clocks and transmission timing (shared by all sources)."""

    clock_ppm_std: float = 30.0  # crystal rate error, 1 sigma [L]
    latency_s: tuple[float, float] = (0.2e-3, 0.6e-3)  # fixed per sensor, uniform range [L]
    jitter_s: tuple[float, float] = (0.1e-3, 1.0e-3)  # per sample, uniform range [L]
    frame_loss_rate: float = 1e-4  # probability that one frame never reaches the logger [L]


@dataclass(frozen=True)
class ImuConfig:
    """One J1939 IMU model (the three IMUs are the same part)."""

    rate_hz: float = 100.0  # [H] typical output every 10 ms
    filter_tau_s: float = 0.02  # sensor low-pass, configurable 10-100 ms [H]; 0 = off
    fusion_tau_s: float = 1.0  # complementary-filter crossover; 0 = accelerometer tilt only [L]
    gyro_noise_deg_s_rthz: tuple[float, float] = (0.007, 0.01)  # per-sensor uniform range [H]
    accel_noise_ug_rthz: tuple[float, float] = (60.0, 120.0)  # per-sensor uniform range [H]
    mount_bias_deg: tuple[float, float] = (0.05, 0.2)  # |bias| uniform range, random sign [L]
    gyro_bias_deg_s_std: float = 0.05  # turn-on bias per axis [L]
    gyro_drift_deg_s_std: float = 0.01  # slow bias wander (Ornstein-Uhlenbeck) [L]
    accel_bias_m_s2_std: float = 0.01  # turn-on bias per axis (~1 mg) [L]
    accel_drift_m_s2_std: float = 0.003  # slow bias wander [L]
    drift_tau_s: float = 300.0  # correlation time of the wander [L]


@dataclass(frozen=True)
class PressureConfig:
    """HYDAC HDA 4400 class transducer, 400 bar range [H]."""

    rate_hz: float = 100.0
    full_scale_pa: float = 400.0 * BAR_PA
    offset_fs_std: float = 0.002  # offset error 1 sigma, clipped at the accuracy class
    gain_fs_std: float = 0.002  # gain error at full scale, 1 sigma, clipped likewise
    accuracy_fs: float = 0.005  # +-0.5 % FS typical [H]
    nonlinearity_fs: float = 0.003  # 0.3 % FS [H]: bow amplitude drawn in +-this
    hysteresis_fs: float = 0.004  # 0.4 % FS [H]: play width drawn in (0.5..1) x this
    repeatability_fs: float = 0.001  # 0.1 % FS [H]: 3 sigma of a slow wander
    repeatability_tau_s: float = 20.0  # [L]
    zero_drift_fs_per_k: float = 0.00015  # 0.015 %/K [H]: coefficient drawn in +-this
    reference_temp_c: float = 25.0  # calibration temperature [L]
    noise_pa: float = 0.2 * BAR_PA  # white, per output sample [H]
    rise_time_s: float = 1.5e-3  # 10-90 % [H]
    output_max_fs: float = 1.2  # output stage saturates here; below zero it clamps at 0 [L]


@dataclass(frozen=True)
class EngineConfig:
    """Engine ECU traffic that downstream must ignore."""

    eec1_rate_hz: float = 50.0  # engine-speed dependent in J1939; 20 ms here [L]
    et1_rate_hz: float = 1.0
    speed_noise_rpm: float = 1.0  # crank-sensor measurement noise [L]


@dataclass(frozen=True)
class SuiteConfig:
    """Whole suite: which sources, and their models."""

    imu: ImuConfig = field(default_factory=ImuConfig)
    pressure: PressureConfig = field(default_factory=PressureConfig)
    engine: EngineConfig = field(default_factory=EngineConfig)
    bus: BusConfig = field(default_factory=BusConfig)
    include_engine: bool = True


# --------------------------------------------------------------------------- outputs and states


@dataclass(frozen=True)
class MessageStream:
    """Samples of one message of one source, as the logger receives them (lost frames removed).

    ``t_tx_s`` is when the frame is ready to go on the bus (sample instant + latency + jitter,
    truth time base); ``t_sample_s`` is when the sensor sampled. ``signals`` are physical
    values in DBC units; NaN means "not available" (sent as all-ones).
    """

    source: str
    kind: str
    t_tx_s: np.ndarray
    t_sample_s: np.ndarray
    signals: dict[str, np.ndarray]

    def __len__(self) -> int:
        return int(self.t_tx_s.shape[0])


@dataclass(frozen=True)
class ClockState:
    """Per-source clock: phase of the first sample, rate error, processing latency."""

    phase_s: float
    ppm: float
    latency_s: float


@dataclass(frozen=True)
class ImuState:
    """Per-session random state of one IMU (drawn once from the seed)."""

    clock: ClockState
    pitch_mount_bias_rad: float
    roll_mount_bias_rad: float
    gyro_bias_rad_s: tuple[float, float, float]  # pitch, roll, yaw axes
    accel_bias_m_s2: tuple[float, float, float]  # x (longitudinal), y (lateral), z (vertical)
    gyro_noise_rad_s_rthz: float
    accel_noise_m_s2_rthz: float


@dataclass(frozen=True)
class PressureState:
    """Per-session random state of one pressure transducer."""

    clock: ClockState
    offset_pa: float
    gain_error: float  # relative
    nonlinearity_pa: float  # bow amplitude at mid-scale, signed
    hysteresis_pa: float  # full play width (raise vs lower difference)
    zero_drift_pa_per_k: float
    temp_offset_k: float  # sensor body vs oil temperature


# what belongs to the installed sensor, not to the session (``SensorSuite.draw_states``)
INSTALLATION_FIELDS: dict[type, tuple[str, ...]] = {
    ImuState: (
        "pitch_mount_bias_rad",
        "roll_mount_bias_rad",
        "gyro_noise_rad_s_rthz",
        "accel_noise_m_s2_rthz",
    ),
    PressureState: (
        "offset_pa",
        "gain_error",
        "nonlinearity_pa",
        "hysteresis_pa",
        "zero_drift_pa_per_k",
    ),
}


@dataclass(frozen=True)
class SuiteOutput:
    """All message streams of one session plus the drawn sensor states (for tests/diagnosis)."""

    streams: list[MessageStream]
    states: dict[str, ImuState | PressureState | ClockState]

    def stream(self, source: str, kind: str) -> MessageStream:
        """The stream of one source's message kind."""
        for s in self.streams:
            if s.source == source and s.kind == kind:
                return s
        raise KeyError((source, kind))


# --------------------------------------------------------------------------- random streams


def sensor_seed_sequence(seed: int, source: str) -> np.random.SeedSequence:
    """Per-source seed: stable whatever other sources are enabled."""
    return np.random.SeedSequence(entropy=int(seed), spawn_key=(zlib.crc32(source.encode()),))


def _rngs(seed: int, source: str) -> tuple[np.random.Generator, ...]:
    """Three independent generators: session parameters, signal noise, timing/loss."""
    return tuple(np.random.default_rng(s) for s in sensor_seed_sequence(seed, source).spawn(3))


def _draw_clock(rng: np.random.Generator, period_s: float, bus: BusConfig) -> ClockState:
    return ClockState(
        phase_s=float(rng.uniform(0.0, period_s)),
        ppm=float(rng.normal(0.0, bus.clock_ppm_std)),
        latency_s=float(rng.uniform(*bus.latency_s)),
    )


def draw_imu_state(rng: np.random.Generator, cfg: ImuConfig, bus: BusConfig) -> ImuState:
    """Draw one IMU's session state (mounting bias, turn-on biases, noise densities, clock)."""
    clock = _draw_clock(rng, 1.0 / cfg.rate_hz, bus)
    signs = rng.choice([-1.0, 1.0], size=2)
    mount = np.deg2rad(rng.uniform(*cfg.mount_bias_deg, size=2)) * signs
    gyro_bias = np.deg2rad(rng.normal(0.0, cfg.gyro_bias_deg_s_std, size=3))
    accel_bias = rng.normal(0.0, cfg.accel_bias_m_s2_std, size=3)
    return ImuState(
        clock=clock,
        pitch_mount_bias_rad=float(mount[0]),
        roll_mount_bias_rad=float(mount[1]),
        gyro_bias_rad_s=tuple(float(v) for v in gyro_bias),
        accel_bias_m_s2=tuple(float(v) for v in accel_bias),
        gyro_noise_rad_s_rthz=float(np.deg2rad(rng.uniform(*cfg.gyro_noise_deg_s_rthz))),
        accel_noise_m_s2_rthz=float(rng.uniform(*cfg.accel_noise_ug_rthz) * UG_TO_M_S2),
    )


def draw_pressure_state(
    rng: np.random.Generator, cfg: PressureConfig, bus: BusConfig
) -> PressureState:
    """Draw one transducer's session state (offset/gain, non-linearity, hysteresis, drift)."""
    fs = cfg.full_scale_pa
    lim = cfg.accuracy_fs
    return PressureState(
        clock=_draw_clock(rng, 1.0 / cfg.rate_hz, bus),
        offset_pa=float(np.clip(rng.normal(0.0, cfg.offset_fs_std), -lim, lim) * fs),
        gain_error=float(np.clip(rng.normal(0.0, cfg.gain_fs_std), -lim, lim)),
        nonlinearity_pa=float(rng.uniform(-1.0, 1.0) * cfg.nonlinearity_fs * fs),
        hysteresis_pa=float(rng.uniform(0.5, 1.0) * cfg.hysteresis_fs * fs),
        zero_drift_pa_per_k=float(rng.uniform(-1.0, 1.0) * cfg.zero_drift_fs_per_k * fs),
        temp_offset_k=float(rng.normal(0.0, 2.0)),
    )


# --------------------------------------------------------------------------- signal helpers


def lowpass(x: np.ndarray, dt_s: float, tau_s: float) -> np.ndarray:
    """Causal first-order low-pass (exact discretisation), started at steady state."""
    if tau_s <= 0.0 or x.size == 0:
        return np.asarray(x, dtype=float).copy()
    alpha = -np.expm1(-dt_s / tau_s)
    y, _ = lfilter([alpha], [1.0, alpha - 1.0], x, zi=[(1.0 - alpha) * x[0]])
    return y


def lowpass_noise_gain(dt_s: float, tau_s: float) -> float:
    """Variance gain of ``lowpass`` for white input (alpha / (2 - alpha)); 1 when off."""
    if tau_s <= 0.0:
        return 1.0
    alpha = -np.expm1(-dt_s / tau_s)
    return float(alpha / (2.0 - alpha))


def ornstein_uhlenbeck(
    rng: np.random.Generator, n: int, dt_s: float, std: float, tau_s: float
) -> np.ndarray:
    """Stationary Ornstein-Uhlenbeck process (slow drift), exact discretisation."""
    if std <= 0.0 or n == 0:
        return np.zeros(n)
    rho = float(np.exp(-dt_s / tau_s))
    e = rng.standard_normal(n)
    e *= std  # in place: the same products as (e * std) * sqrt(...), no temporaries
    e *= np.sqrt(1.0 - rho * rho)
    x0 = rng.normal(0.0, std)
    y, _ = lfilter([1.0], [1.0, -rho], e, zi=[rho * x0])
    return y


def complementary_angle(
    angle_acc_rad: np.ndarray, rate_rad_s: np.ndarray, dt_s: float, tau_s: float
) -> np.ndarray:
    """Fused angle: accelerometer tilt below 1/tau, integrated gyro above (first order)."""
    if tau_s <= 0.0:
        return angle_acc_rad.copy()
    beta = dt_s / (tau_s + dt_s)
    a = 1.0 - beta
    u = (a * dt_s) * rate_rad_s
    u += beta * angle_acc_rad
    y, _ = lfilter([1.0], [1.0, -a], u, zi=[a * angle_acc_rad[0]])
    return y


def play_hysteresis(x: np.ndarray, width: float) -> np.ndarray:
    """Play (backlash) operator: output follows the input only once it moves width/2 away.

    Sequential by nature (each output depends on the last), so compiled (``_play``): float64
    arithmetic, the same results as the Python loop it replaces; the output keeps ``x``'s dtype.
    """
    if width <= 0.0 or x.size == 0:
        return x.copy()
    y = _play(np.ascontiguousarray(x, dtype=np.float64), 0.5 * float(width))
    return y if x.dtype == np.float64 else y.astype(x.dtype)


@njit(cache=True)
def _play(x: np.ndarray, h: float) -> np.ndarray:
    """The play operator's loop on a float64 array, half-width ``h``."""
    y = np.empty_like(x)
    prev = x[0]
    for i in range(x.shape[0]):
        xi = x[i]
        if xi > prev + h:
            prev = xi - h
        elif xi < prev - h:
            prev = xi + h
        y[i] = prev
    return y


def sample_times(t_start_s: float, t_end_s: float, rate_hz: float, clock: ClockState) -> np.ndarray:
    """Sample instants of a source's own clock within the truth span (truth time base)."""
    period = (1.0 / rate_hz) * (1.0 + clock.ppm * 1e-6)
    n = int(np.floor((t_end_s - t_start_s - clock.phase_s) / period)) + 1
    return t_start_s + clock.phase_s + period * np.arange(max(n, 0))


def latest_index(t_s: np.ndarray, t_sample_s: np.ndarray) -> np.ndarray:
    """Index of the latest internal sample at or before each output instant (sample-and-hold)."""
    return np.clip(np.searchsorted(t_s, t_sample_s, side="right") - 1, 0, t_s.shape[0] - 1)


def _grid_dt(t_s: np.ndarray) -> float:
    if t_s.size < 2:
        raise ValueError("truth needs at least two samples")
    return float(np.median(np.diff(t_s)))


def _get(truth: Mapping[str, np.ndarray], key: str, n: int) -> np.ndarray:
    """A truth signal as float64 (read-only: the truth's own array when it already is one), or
    zeros when the simulator does not provide it (documented keys)."""
    v = truth.get(key)
    if v is None:
        return np.zeros(n)
    a = np.asarray(v, dtype=float)
    return a if a.shape == (n,) else np.broadcast_to(a, (n,)).astype(float)


@dataclass
class _Grid:
    """One session's truth time grid and what its sensors share (computed once per session:
    the grid step is a median over the whole session, and all IMUs see the same roll)."""

    t: np.ndarray
    dt: float
    gradients: dict[str, np.ndarray] = field(default_factory=dict)

    @classmethod
    def of(cls, truth: Mapping[str, np.ndarray]) -> _Grid:
        """The grid of a truth dict (``t_s``)."""
        t = np.asarray(truth["t_s"], dtype=float)
        return cls(t, _grid_dt(t))

    def gradient(self, truth: Mapping[str, np.ndarray], key: str) -> np.ndarray:
        """``np.gradient`` of a truth signal over the grid, memoised by key (read-only)."""
        if key not in self.gradients:
            self.gradients[key] = np.gradient(_get(truth, key, self.t.shape[0]), self.t)
        return self.gradients[key]


def _emit(
    source: str,
    kind: str,
    t_sample_s: np.ndarray,
    t_ready_s: np.ndarray,
    signals: dict[str, np.ndarray],
    rng: np.random.Generator,
    loss_rate: float,
) -> MessageStream:
    """Drop lost frames and wrap one message's samples."""
    keep = np.flatnonzero(rng.random(t_sample_s.shape[0]) >= loss_rate)  # one mask scan
    return MessageStream(
        source=source,
        kind=kind,
        t_tx_s=t_ready_s[keep],
        t_sample_s=t_sample_s[keep],
        signals={k: np.asarray(v, dtype=float)[keep] for k, v in signals.items()},
    )


def _ready_times(
    t_sample_s: np.ndarray, clock: ClockState, rng: np.random.Generator, bus: BusConfig
) -> np.ndarray:
    return t_sample_s + clock.latency_s + rng.uniform(*bus.jitter_s, size=t_sample_s.shape[0])


# --------------------------------------------------------------------------- IMU


@dataclass(frozen=True)
class ImuMount:
    """Which truth signals an IMU sees (see the module docstring, "Sensor axes")."""

    angle_key: str
    rate_key: str | None  # None: differentiate the absolute angle
    accel_x_key: str  # kinematic acceleration along the sensor x axis (optional key)
    accel_z_key: str  # along the sensor z axis (optional key)
    roll_key: str = "body_roll_rad"


IMU_MOUNTS: dict[str, ImuMount] = {
    BODY_IMU: ImuMount(
        "body_pitch_rad", "body_pitch_rate_rad_s", "body_accel_x_m_s2", "body_accel_z_m_s2"
    ),
    BOOM_IMU: ImuMount(
        "boom_angle_abs_rad", None, "boom_imu_accel_along_m_s2", "boom_imu_accel_tangential_m_s2"
    ),
    TILT_IMU: ImuMount(
        "bucket_angle_abs_rad", None, "tilt_imu_accel_x_m_s2", "tilt_imu_accel_z_m_s2"
    ),
}


def simulate_imu(
    truth: Mapping[str, np.ndarray],
    mount: ImuMount,
    state: ImuState,
    cfg: ImuConfig,
    noise_rng: np.random.Generator,
    *,
    grid: _Grid | None = None,
) -> tuple[np.ndarray, dict[str, dict[str, np.ndarray]]]:
    """One IMU: sample instants and per-message physical signals (deg, deg/s, m/s^2, deg/s^2).

    ``grid``: the session's ``_Grid`` when several sensors share it (else computed here).
    Sums are accumulated in place (fewer temporaries), term by term in the written order.
    """
    grid = grid or _Grid.of(truth)
    t, dt = grid.t, grid.dt
    n = t.shape[0]
    fs_int = 1.0 / dt
    if fs_int < 2.0 * cfg.rate_hz:
        raise ValueError(f"truth at {fs_int:.0f} Hz is too coarse for a {cfg.rate_hz} Hz IMU")

    theta = _get(truth, mount.angle_key, n)
    phi = _get(truth, mount.roll_key, n)
    q = (
        _get(truth, mount.rate_key, n)
        if mount.rate_key is not None and mount.rate_key in truth
        else grid.gradient(truth, mount.angle_key)
    )
    p = grid.gradient(truth, mount.roll_key)
    r = np.zeros(n)
    ax, az = _get(truth, mount.accel_x_key, n), _get(truth, mount.accel_z_key, n)

    # mounting misalignment: the sensor frame is pitched/rolled by its bias
    b = state.pitch_mount_bias_rad
    th_s = theta + b
    ph_s = phi + state.roll_mount_bias_rad
    ax_s = ax * np.cos(b) + az * np.sin(b)
    az_s = -ax * np.sin(b) + az * np.cos(b)

    # specific force (gravity included) + bias + drift + white noise
    sig_a = state.accel_noise_m_s2_rthz * np.sqrt(fs_int / 2.0)
    ab = state.accel_bias_m_s2

    def accel_err(i: int) -> np.ndarray:
        """bias + drift + white noise (draws: the drift's, then the noise's)."""
        err = ornstein_uhlenbeck(noise_rng, n, dt, cfg.accel_drift_m_s2_std, cfg.drift_tau_s)
        err += ab[i]
        noise = noise_rng.standard_normal(n)
        noise *= sig_a
        err += noise
        return err

    # kinematic + gravity, then the error (G cos(theta_s) is shared by fy and fz)
    fx = np.sin(th_s)
    fx *= G_M_S2
    fx += ax_s
    fx += accel_err(0)
    g_cos = np.cos(th_s)
    g_cos *= G_M_S2
    fy = g_cos * np.sin(ph_s)
    fy += accel_err(1)
    fz = g_cos * np.cos(ph_s)
    fz += az_s
    fz += accel_err(2)

    # gyro: inertial rate + turn-on bias + slow drift + white noise
    sig_g = state.gyro_noise_rad_s_rthz * np.sqrt(fs_int / 2.0)
    drift_std = np.deg2rad(cfg.gyro_drift_deg_s_std)
    gyro = []
    for i, w in enumerate((q, p, r)):
        rate = w + state.gyro_bias_rad_s[i]
        rate += ornstein_uhlenbeck(noise_rng, n, dt, drift_std, cfg.drift_tau_s)
        noise = noise_rng.standard_normal(n)
        noise *= sig_g
        rate += noise
        gyro.append(rate)
    gq, gp, gr = gyro

    # fused angles (complementary filter), then the sensor's output low-pass
    pitch_acc = np.arctan2(fx, np.hypot(fy, fz))
    roll_acc = np.arctan2(fy, fz)
    pitch = complementary_angle(pitch_acc, gq, dt, cfg.fusion_tau_s)
    roll = complementary_angle(roll_acc, gp, dt, cfg.fusion_tau_s)
    tau = cfg.filter_tau_s
    internal = {
        "pitch": lowpass(pitch, dt, tau),
        "roll": lowpass(roll, dt, tau),
        "q": lowpass(gq, dt, tau),
        "p": lowpass(gp, dt, tau),
        "r": lowpass(gr, dt, tau),
        "fx": lowpass(fx, dt, tau),
        "fy": lowpass(fy, dt, tau),
        "fz": lowpass(fz, dt, tau),
    }

    ts = sample_times(float(t[0]), float(t[-1]), cfg.rate_hz, state.clock)
    idx = latest_index(t, ts)
    out = {k: v[idx] for k, v in internal.items()}

    def ang_acc(rate: np.ndarray) -> np.ndarray:
        """On-sensor derivative of the filtered gyro between consecutive output samples."""
        if rate.size < 2:
            return np.zeros_like(rate)
        d = np.empty_like(rate)
        d[1:] = np.diff(rate) / np.diff(ts)
        d[0] = d[1]
        return d

    zeros = np.zeros(ts.shape[0])
    latency_ms = np.full(ts.shape[0], 1e3 * (state.clock.latency_s + tau))
    deg = np.rad2deg
    msgs = {
        SSI2: {
            "PitchAngle": deg(out["pitch"]),
            "RollAngle": deg(out["roll"]),
            "PitchRollCompensated": zeros,
            "PitchAngleFOM": zeros,
            "RollAngleFOM": zeros,
            "PitchRollLatency": latency_ms,
        },
        ARI: {
            "PitchRate": deg(out["q"]),
            "RollRate": deg(out["p"]),
            "YawRate": deg(out["r"]),
            "PitchRateFOM": zeros,
            "RollRateFOM": zeros,
            "YawRateFOM": zeros,
            "RateLatency": latency_ms,
        },
        ACCS: {
            "LateralAcc": out["fy"],
            "LongitudinalAcc": out["fx"],
            "VerticalAcc": out["fz"],
            "LateralAccFOM": zeros,
            "LongitudinalAccFOM": zeros,
            "VerticalAccFOM": zeros,
        },
        ANGACC: {
            "PitchAngAcc": deg(ang_acc(out["q"])),
            "RollAngAcc": deg(ang_acc(out["p"])),
            "YawAngAcc": deg(ang_acc(out["r"])),
        },
    }
    return ts, msgs


# --------------------------------------------------------------------------- pressure


def simulate_pressure(
    truth: Mapping[str, np.ndarray],
    key: str,
    state: PressureState,
    cfg: PressureConfig,
    oil_temp_c: np.ndarray,
    noise_rng: np.random.Generator,
    *,
    grid: _Grid | None = None,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """One transducer: sample instants and {Pressure [kPa], SensorTemp [degC]}.

    The rise-time lag and the wander are recursive (whole grid); the static error terms are
    per sample, so they are evaluated at the sampled instants only (the same numbers).
    """
    grid = grid or _Grid.of(truth)
    t, dt = grid.t, grid.dt
    n = t.shape[0]
    fs = cfg.full_scale_pa
    p = lowpass(_get(truth, key, n), dt, cfg.rise_time_s / 2.2)
    temp = oil_temp_c + state.temp_offset_k
    wander = ornstein_uhlenbeck(
        noise_rng, n, dt, cfg.repeatability_fs * fs / 3.0, cfg.repeatability_tau_s
    )
    ts = sample_times(float(t[0]), float(t[-1]), cfg.rate_hz, state.clock)
    idx = latest_index(t, ts)
    p_s = p[idx]
    u = np.clip(p_s / fs, 0.0, 1.0)
    static = (
        p_s * (1.0 + state.gain_error)
        + state.offset_pa
        + state.nonlinearity_pa * 4.0 * u * (1.0 - u)
        + state.zero_drift_pa_per_k * (temp[idx] - cfg.reference_temp_c)
        + wander[idx]
    )
    y = play_hysteresis(static, state.hysteresis_pa)
    noise = noise_rng.standard_normal(ts.shape[0])
    noise *= cfg.noise_pa
    y += noise
    y = np.clip(y, 0.0, cfg.output_max_fs * fs)
    return ts, {"Pressure": y * 1e-3, "SensorTemp": np.round(np.interp(ts, t, temp))}


def oil_temperature_c(
    t_s: np.ndarray, rng: np.random.Generator, given: float | np.ndarray | None = None
) -> np.ndarray:
    """Hydraulic oil temperature over the session: given, or a drawn warm-up curve [L]."""
    if given is not None:
        return np.broadcast_to(np.asarray(given, dtype=float), t_s.shape).astype(float)
    t0 = rng.uniform(5.0, 45.0)
    t_end = max(t0, rng.uniform(45.0, 60.0))
    tau = rng.uniform(600.0, 1800.0)
    return t_end - (t_end - t0) * np.exp(-(t_s - t_s[0]) / tau)


# --------------------------------------------------------------------------- suite


class SensorSuite:
    """The thesis's sensors + engine ECU: truth dict -> message streams (one per source/kind)."""

    def __init__(self, config: SuiteConfig | None = None) -> None:
        self.config = config or SuiteConfig()

    def with_(self, **changes: object) -> SensorSuite:
        """A suite with some top-level config fields replaced."""
        return SensorSuite(replace(self.config, **changes))

    def draw_states(
        self, seed: int, installation_seed: int | None = None
    ) -> dict[str, ImuState | PressureState | ClockState]:
        """The per-session random state of every source (deterministic in the seeds).

        With ``installation_seed`` (one per machine), what belongs to the installed sensor is
        drawn from it and shared by all of the machine's sessions (``INSTALLATION_FIELDS``: a
        transducer's offset, gain error, non-linearity, hysteresis and drift coefficient; an
        IMU's mounting misalignment and noise densities), as on a real machine whose sensors a
        calibration session characterises once; turn-on biases, clocks, temperature offsets
        and noise stay per session. Without it every session draws its own sensors."""
        c = self.config
        states: dict[str, ImuState | PressureState | ClockState] = {}
        for name in IMUS:
            states[name] = draw_imu_state(_rngs(seed, name)[0], c.imu, c.bus)
        for name in PRESSURES:
            states[name] = draw_pressure_state(_rngs(seed, name)[0], c.pressure, c.bus)
        states[ENGINE_ECU] = _draw_clock(
            _rngs(seed, ENGINE_ECU)[0], 1.0 / c.engine.eec1_rate_hz, c.bus
        )
        if installation_seed is not None:
            installed = self.draw_states(installation_seed)
            for name, state in states.items():
                keep = INSTALLATION_FIELDS.get(type(state), ())
                states[name] = replace(state, **{f: getattr(installed[name], f) for f in keep})
        return states

    def simulate(
        self,
        truth: Mapping[str, np.ndarray],
        seed: int,
        oil_temp_c: float | np.ndarray | None = None,
        installation_seed: int | None = None,
    ) -> SuiteOutput:
        """All streams of one session. ``oil_temp_c`` defaults to truth["oil_temperature_c"];
        ``installation_seed``: the machine's installed sensors (``draw_states``)."""
        c = self.config
        bus = c.bus
        grid = _Grid.of(truth)
        t = grid.t
        states = self.draw_states(seed, installation_seed)
        streams: list[MessageStream] = []

        for name in IMUS:
            _, noise_rng, timing_rng = _rngs(seed, name)
            st = states[name]
            assert isinstance(st, ImuState)
            ts, msgs = simulate_imu(truth, IMU_MOUNTS[name], st, c.imu, noise_rng, grid=grid)
            ready = _ready_times(ts, st.clock, timing_rng, bus)
            for kind in IMU_KINDS:
                streams.append(
                    _emit(name, kind, ts, ready, msgs[kind], timing_rng, bus.frame_loss_rate)
                )

        temp_rng = np.random.default_rng(sensor_seed_sequence(seed, "oil_temperature"))
        given = oil_temp_c if oil_temp_c is not None else truth.get("oil_temperature_c")
        oil = oil_temperature_c(t, temp_rng, given)
        keys = {HEAD_PRESSURE: "head_sensor_pressure_pa", ROD_PRESSURE: "rod_sensor_pressure_pa"}
        for name in PRESSURES:
            _, noise_rng, timing_rng = _rngs(seed, name)
            st = states[name]
            assert isinstance(st, PressureState)
            ts, sig = simulate_pressure(
                truth, keys[name], st, c.pressure, oil, noise_rng, grid=grid
            )
            ready = _ready_times(ts, st.clock, timing_rng, bus)
            streams.append(_emit(name, HYDP, ts, ready, sig, timing_rng, bus.frame_loss_rate))

        if c.include_engine:
            st = states[ENGINE_ECU]
            assert isinstance(st, ClockState)
            streams.extend(_engine_streams(truth, t, oil, st, c.engine, bus, seed))
        return SuiteOutput(streams=streams, states=states)


def _engine_streams(
    truth: Mapping[str, np.ndarray],
    t: np.ndarray,
    oil_c: np.ndarray,
    clock: ClockState,
    cfg: EngineConfig,
    bus: BusConfig,
    seed: int,
) -> list[MessageStream]:
    """EEC1 (engine speed) and ET1 (temperatures): unrelated traffic on the same bus."""
    _, noise_rng, timing_rng = _rngs(seed, ENGINE_ECU)
    rpm = _get(truth, "engine_speed_rpm", t.shape[0])
    ts = sample_times(float(t[0]), float(t[-1]), cfg.eec1_rate_hz, clock)
    n = ts.shape[0]
    nan = np.full(n, np.nan)
    eec1 = {
        "EngTorqueMode": np.zeros(n),
        "DriversDemandEngPercentTorque": nan,
        "ActualEngPercentTorque": nan,
        "EngSpeed": np.interp(ts, t, rpm) + noise_rng.standard_normal(n) * cfg.speed_noise_rpm,
        "SrcAddrssOfCntrllngDvcFrEngCtrl": nan,
        "EngStarterMode": np.zeros(n),
        "EngDemandPercentTorque": nan,
    }
    out = [
        _emit(
            ENGINE_ECU,
            EEC1,
            ts,
            _ready_times(ts, clock, timing_rng, bus),
            eec1,
            timing_rng,
            bus.frame_loss_rate,
        )
    ]
    ts1 = sample_times(
        float(t[0]), float(t[-1]), cfg.et1_rate_hz, replace(clock, phase_s=clock.phase_s * 0.5)
    )
    m = ts1.shape[0]
    et1 = {
        "EngCoolantTemp": np.round(85.0 + 0.3 * (np.interp(ts1, t, oil_c) - 50.0)),
        "EngFuelTemp1": np.full(m, np.nan),
        "EngOilTemp1": np.interp(ts1, t, oil_c) + 30.0,
    }
    out.append(
        _emit(
            ENGINE_ECU,
            ET1,
            ts1,
            _ready_times(ts1, clock, timing_rng, bus),
            et1,
            timing_rng,
            bus.frame_loss_rate,
        )
    )
    return out
