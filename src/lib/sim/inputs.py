"""The exogenous inputs of one session: what a plan hands to ``lib.sim.dynamics``.

``SessionInputs`` is the one interface between the session builders (``lib.sim.operator``,
``lib.sim.terrain``, ``lib.sim.scenarios``) and the truth model; it holds no physics. The sign
conventions of its signals are documented with the modules that build them: lever, boom
fraction and bucket tilt in ``lib.sim.operator``; vehicle speed, terrain, road profile and BSS
in ``lib.sim.terrain``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class SessionInputs:
    """Exogenous inputs of one session, sampled at ``fs_hz`` (all arrays the same length)."""

    fs_hz: float
    lift_command: np.ndarray  # spool opening, -1 (lower) .. +1 (raise)
    bucket_tilt_rad: np.ndarray  # operator's bucket tilt relative to the levelling reference
    engine_speed_rpm: np.ndarray
    vehicle_speed_m_s: np.ndarray  # longitudinal, ground frame
    vehicle_accel_m_s2: np.ndarray  # its derivative (consistent with the speed)
    terrain_pitch_rad: np.ndarray  # incline under the machine (+ = nose up)
    terrain_roll_rad: np.ndarray
    road_front_m: np.ndarray  # vertical road profile under the front axle (bumps)
    road_rear_m: np.ndarray
    bss_engaged: np.ndarray  # bool: boom suspension (ride control) on
    payload_kg: float
    payload_cog_shift_m: float = 0.0  # material distribution: + = towards the cutting edge
    payload_cog_height_shift_m: float = 0.0  # + = heaped higher
    initial_boom_angle_rad: float | None = None  # None: resting on the lower stop
    oil_temperature_c: float = 50.0
    # the operator's closed loop: per sample, the frame-relative boom angle the current lever
    # pulse aims at (NaN: open loop); the operator eases the lever off as the boom nears it
    lever_target_rad: np.ndarray | None = None

    @property
    def n_steps(self) -> int:
        """Number of input samples."""
        return int(self.lift_command.shape[0])

    @property
    def duration_s(self) -> float:
        """Session length in seconds."""
        return self.n_steps / self.fs_hz


# the per-sample fields of SessionInputs (all the same length)
ARRAY_FIELDS = (
    "lift_command",
    "bucket_tilt_rad",
    "engine_speed_rpm",
    "vehicle_speed_m_s",
    "vehicle_accel_m_s2",
    "terrain_pitch_rad",
    "terrain_roll_rad",
    "road_front_m",
    "road_rear_m",
    "bss_engaged",
)
