"""Plant-only settings the paper does not fix: integrator step, weld stiffness, sensor noise, drawing geoms."""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the optional zero-mean Gaussian sensor noise (all zero: exact sensors)."""

    star_sensor_rad: float = 0.0
    gyro_rad_s: float = 0.0
    camera_position_m: float = 0.0
    camera_angle_rad: float = 0.0

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not value >= 0.0:  # also rejects NaN
                raise ValueError(f"SensorNoise.{name} must be a non-negative standard deviation, got {value!r}")


@dataclass(frozen=True)
class PlantSettings:
    """How the MuJoCo plant is built and stepped (physics settings, not robot parameters)."""

    timestep_s: float = 1e-3
    integrator: str = "RK4"
    #: Weld (gripper) constraint softness, MuJoCo solref (time constant [s], damping ratio) and solimp. 5 ms (five
    #: steps) keeps the weld stiff; its small violation is what limits angular-momentum conservation after capture.
    weld_solref: tuple[float, float] = (0.005, 1.0)
    weld_solimp: tuple[float, float, float] = (0.9, 0.95, 0.001)
    #: Add non-colliding geoms so the model can be looked at in MuJoCo's viewer (no effect on the physics; costs
    #: ~2 µs per RK4 step, so off by default).
    visual_geoms: bool = False
    noise: SensorNoise = field(default_factory=SensorNoise)
    #: Each motor driver's watchdog [ms]: a drive whose controller wrote no torque for this long since its last
    #: write switches its output off (0 N·m, the motor coasts) until the next write, as a real amplifier does
    #: when its controller stops refreshing it. 0 = none (the plant alone holds a torque until told otherwise);
    #: a run sets it from `RunConfig.drive_watchdog_ms`.
    drive_watchdog_ms: float = 0.0

    def __post_init__(self) -> None:
        if not (0.0 < self.timestep_s <= 0.01):
            raise ValueError(f"PlantSettings.timestep_s must be in (0, 0.01] s, got {self.timestep_s!r}")
        step_ns = self.timestep_s * 1e9
        if abs(step_ns - round(step_ns)) > 1e-6:
            raise ValueError(f"PlantSettings.timestep_s must be a whole number of ns, got {self.timestep_s!r}")
        steps = self.drive_watchdog_ms * 1e6 / step_ns
        if not (math.isfinite(steps) and steps >= 0.0) or abs(steps - round(steps)) > 1e-6:
            raise ValueError(f"PlantSettings.drive_watchdog_ms must be finite, >= 0 and a whole number of physics "
                             f"steps ({step_ns * 1e-6:g} ms), got {self.drive_watchdog_ms!r}")
        if self.integrator not in ("RK4", "Euler", "implicit", "implicitfast"):
            raise ValueError(f"PlantSettings.integrator: unknown MuJoCo integrator {self.integrator!r}")

    @property
    def drive_watchdog_ns(self) -> int:
        """The drive watchdog in integer nanoseconds (0: none)."""
        return int(round(self.drive_watchdog_ms * 1e6))

    @property
    def timestep_ns(self) -> int:
        """The physics step in integer nanoseconds."""
        return int(round(self.timestep_s * 1e9))
