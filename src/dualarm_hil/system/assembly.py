"""Builds the emulated Fig. 4 system from a RunConfig: plant, 12 JCs, sensor and controller nodes, planner."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from dualarm_hil.bus import Codec, load_database
from dualarm_hil.nodes.controllers import EndEffectorController, ReactionWheelController
from dualarm_hil.nodes.sensors import CameraNode, GncNode
from dualarm_hil.planner.node import JOINTS, PlannerConfig, PlannerNode
from dualarm_hil.planner.supervision import SupervisionConfig
from dualarm_hil.planner.velocity import VelocityGains
from dualarm_hil.plant.plant import Plant
from dualarm_hil.plant.settings import PlantSettings, SensorNoise
from dualarm_hil.robot.params import ARMS, Robot, build_robot
from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.jc_tuning import joint_inertias, pid_gains
from firmware_sim.config import JCConfig
from firmware_sim.jc import JointController

MS = 1_000_000


def robot_for(cfg: RunConfig) -> Robot:
    """The robot of the run's case, with the run's target velocity."""
    robot = build_robot(cfg.case, balance_arm=cfg.balance_arm, frames=cfg.frames)
    if cfg.wheel_torque_limit_nm != robot.wheel_torque_limit_nm:
        robot = replace(robot, wheel_torque_limit_nm=float(cfg.wheel_torque_limit_nm))
    return robot.with_target_velocity(np.array(cfg.target_velocity), np.deg2rad(cfg.target_angular_velocity_deg))


@dataclass
class System:
    """Every component of one emulated system, not yet attached to an executor."""

    robot: Robot
    plant: Plant
    joints: list[JointController]
    cameras: dict[str, CameraNode]
    gnc: GncNode
    rwc: ReactionWheelController
    eecs: dict[str, EndEffectorController]
    planner: PlannerNode
    #: The bus model's random stream (jitter, loss), spawned from the run's seed after the plant's.
    bus_rng: np.random.Generator

    @property
    def nodes(self) -> list:
        """The CAN nodes, planner first."""
        return [self.planner, *self.joints, *self.cameras.values(), self.gnc, self.rwc, *self.eecs.values()]

    def rejected_frames(self) -> dict[str, int]:
        """Rejected frames by reason, summed over every node's codec."""
        total: dict[str, int] = {}
        for node in self.nodes:
            for reason, n in node.codec.rejections.items():
                total[str(reason)] = total.get(str(reason), 0) + n
        return total


def build_system(cfg: RunConfig) -> System:
    """Assemble the system of ``cfg``; every random stream is spawned from one seeded generator."""
    robot = robot_for(cfg)
    rng = np.random.default_rng(cfg.seed)
    noise = SensorNoise(star_sensor_rad=float(np.deg2rad(cfg.star_sensor_noise_deg)), gyro_rad_s=cfg.gyro_noise_rad_s,
                        camera_position_m=cfg.camera_position_noise_m,
                        camera_angle_rad=float(np.deg2rad(cfg.camera_angle_noise_deg)))
    plant = Plant(robot, rng=rng.spawn(1)[0], settings=PlantSettings(noise=noise,
                                                                      drive_watchdog_ms=cfg.drive_watchdog_ms))
    bus_rng, drift_rng = rng.spawn(2)  # spawned after the plant's stream, which stays as it was
    db = load_database()
    stream_ns = int(round(1e9 / cfg.telemetry_stream_hz)) if cfg.telemetry_stream_hz > 0 else None
    inertia = joint_inertias(plant.model, plant.data, list(plant.index.joint_qvel))
    joints = []
    for i, (joint, drift) in enumerate(zip(JOINTS, jc_drifts_ppm(cfg, drift_rng), strict=True)):
        jc_cfg = JCConfig(planner_period_ns=cfg.cycle_ns, activation=cfg.activation, stream_period_ns=stream_ns,
                          gains=pid_gains(float(inertia[i])), clock_drift_ppm=drift,
                          counter_tolerance=cfg.counter_tolerance, watchdog_periods=cfg.jc_watchdog_periods)
        joints.append(JointController(f"JC_{joint}", plant.joint_wires[i], jc_cfg, db=db))
    cameras = {k: CameraNode(plant.cameras[k], latency_ns=int(round(cfg.camera_latency_ms * MS))) for k in ARMS}
    gnc = GncNode(plant.star_sensor, plant.gyro, latency_ns=int(round(cfg.gnc_latency_ms * MS)))
    tol = cfg.counter_tolerance
    rwc = ReactionWheelController(plant.wheel_wires, wheel_inertia=robot.wheel_inertia,
                                  torque_limit_nm=robot.wheel_torque_limit_nm, cycle_ns=cfg.cycle_ns,
                                  codec=Codec(db, node="RWC", counter_tolerance=tol))
    eecs = {k: EndEffectorController(k, plant.gripper_wires[k],
                                     codec=Codec(db, node=f"EEC_{k.upper()}", counter_tolerance=tol)) for k in ARMS}
    pcfg = PlannerConfig(case=cfg.case, method=cfg.method, balance_law=cfg.balance_law,
                         balance_feedback=cfg.balance_feedback,
                         base_feedback_gain=cfg.base_feedback_gain, cycle_ns=cfg.cycle_ns,
                         compute_ns=int(round(cfg.compute_ms * MS)),
                         gains=VelocityGains(cfg.k_position, cfg.k_orientation),
                         compensate_latency=cfg.compensate_latency, capture_policy=cfg.capture_policy,
                         startup_ramp_s=cfg.startup_ramp_s,
                         recover_safe_hold=cfg.recover_safe_hold,
                         supervision=supervision_config(cfg),
                         fault_reaction=cfg.fault_reaction)
    planner = PlannerNode(robot, pcfg)
    return System(robot, plant, joints, cameras, gnc, rwc, eecs, planner, bus_rng)


def supervision_config(cfg: RunConfig) -> SupervisionConfig:
    """How the planner watches the nodes in this run: the run's misses, its JCs' telemetry stream, and a boot
    timeout that waits out the slowest sensor's latency (a camera 3 s late sends its first frame at 3 s)."""
    latency_ns = int(round(max(cfg.camera_latency_ms, cfg.gnc_latency_ms) * MS))
    return SupervisionConfig(enabled=cfg.supervise, misses=cfg.supervision_misses,
                             heartbeat_timeout_periods=cfg.heartbeat_misses + 0.5,
                             stream_frames_per_cycle=cfg.telemetry_stream_hz / cfg.cycle_hz,
                             boot_timeout_ns=SupervisionConfig().boot_timeout_ns + latency_ns)


def jc_drifts_ppm(cfg: RunConfig, rng: np.random.Generator) -> list[float]:
    """Each JC's crystal error: the common ``jc_drift_ppm`` plus a uniform draw in ±``jc_drift_spread_ppm``."""
    spread = rng.uniform(-1.0, 1.0, len(JOINTS)) * cfg.jc_drift_spread_ppm if cfg.jc_drift_spread_ppm else 0.0
    return [float(x) for x in np.zeros(len(JOINTS)) + cfg.jc_drift_ppm + spread]
