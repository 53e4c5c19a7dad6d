"""What a node process hosts: the plant, the planner, the sensor and controller nodes, or some of the 12 JCs.

Every component is the one the lockstep run uses, built by the same assembly (`dualarm_hil.system.assembly`)
from the same `RunConfig`, so gains, drifts, codecs and noise streams are identical; only their wires are
pointed at shared memory (`shm_wires`). The JCs can instead be built from ``jc_config.json`` alone, without
numpy or MuJoCo, which keeps a firmware process light. Each role also says how to report what it did.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from dualarm_hil.component import Job
from dualarm_hil.realtime.shm import WireBlock
from dualarm_hil.realtime.shm_wires import JOINTS, NowFn, SharedGripperWire, SharedJointWire, SharedWheelWire
from dualarm_hil.system.reports import jc_report, planner_report, plant_report, sensor_reports

ROLES = ("plant", "planner", "sensors", "joints")
#: Default shift of the JC ticks after the plant step of the same millisecond: a JC then reads the encoder the
#: plant has just published and its torque is applied from the next plant step on, i.e. about the 1 ms
#: sample-to-actuation delay the lockstep executor has (docs/executors.md).
JC_OFFSET_NS = 500_000
#: JC i also ticks (i mod 5) ms later, so that the twelve boards do not all wake in the same instant (real
#: boards run at arbitrary phases); with 5 ms ticks that puts 2 or 3 JCs in each millisecond.
JC_STAGGER_NS = 1_000_000
#: The sensor process steps 0.25 ms into each millisecond, out of the way of the plant and planner.
SENSORS_OFFSET_NS = 250_000


def jc_offset_ns(joint: str, base_ns: int = JC_OFFSET_NS, stagger_ns: int = JC_STAGGER_NS,
                 period_ns: int = 5_000_000) -> int:
    """Release delay of joint ``joint``'s JC: ``base`` plus its stagger slot within the period."""
    return base_ns + (JOINTS.index(joint) * stagger_ns) % period_ns


@dataclass
class Hosted:
    """The components of one process with their executor options, the DBC nodes among them, and reports."""

    components: list[tuple[Any, dict[str, Any]]] = field(default_factory=list)
    dbc_nodes: list[str] = field(default_factory=list)
    accept_ids: set[int] = field(default_factory=set)
    reporters: list[Callable[[Path | None], dict[str, Any]]] = field(default_factory=list)
    #: A wire block this process created (a stand-alone plant): it closes and unlinks it at the end.
    block: WireBlock | None = None

    def merge(self, other: Hosted) -> Hosted:
        """Both sets of components in one process."""
        return Hosted(self.components + other.components, self.dbc_nodes + other.dbc_nodes,
                      self.accept_ids | other.accept_ids, self.reporters + other.reporters,
                      self.block or other.block)

    def report(self, out_dir: Path | None) -> dict[str, Any]:
        """Every node's report, by node name."""
        nodes: dict[str, Any] = {}
        for reporter in self.reporters:
            nodes.update(reporter(out_dir))
        return nodes


def parse_joints(text: str | Sequence[str] | None) -> list[str]:
    """``"A1,B3"`` (or a list) as joint names; ``None`` or ``"all"`` is all twelve. Raises naming a bad one."""
    if text is None or text == "all":
        return list(JOINTS)
    items = [t.strip().upper() for t in (text.split(",") if isinstance(text, str) else text) if t.strip()]
    bad = [t for t in items if t not in JOINTS]
    if bad or not items:
        raise ValueError(f"unknown joint(s) {', '.join(bad) or '(none given)'}: joints are {', '.join(JOINTS)}")
    if len(set(items)) != len(items):
        raise ValueError(f"joint listed twice in {','.join(items)}")
    return items


def host_joints(joints: Sequence[str], block: WireBlock, now_ns: NowFn, configs: dict[str, Any], *,
                db: Any = None, offset_ns: int = JC_OFFSET_NS) -> Hosted:
    """JCs for ``joints`` with their `JCConfig`s (``configs[node]``), each driving its joint's shared-memory wire."""
    from dualarm_hil.bus import load_database
    from firmware_sim.jc import JointController

    db = db or load_database()
    hosted = Hosted()
    jcs = []
    for joint in joints:
        node = f"JC_{joint}"
        if node not in configs:
            raise ValueError(f"no firmware configuration for {node}")
        jc = JointController(node, SharedJointWire(block, JOINTS.index(joint), now_ns), configs[node], db=db)
        jcs.append(jc)
        hosted.components.append((jc, {"offset_ns": jc_offset_ns(joint, offset_ns, period_ns=jc.config.period_ns)}))
        hosted.dbc_nodes.append(node)
    hosted.reporters.append(lambda _out: {jc.name: jc_report(jc) for jc in jcs})
    return hosted


def jc_configs_of(system: Any) -> dict[str, Any]:
    """Each JC's configuration as the assembly built it, with the torque limit it resolved (a board's flash)."""
    return {jc.name: replace(jc.config, torque_limit_nm=jc.torque_limit_nm) for jc in system.joints}


def host_plant(system: Any, cfg: Any, block: WireBlock, follow: Sequence[str] = ()) -> Hosted:
    """The plant behind the wires, and a sampler of its raw state at ``cfg.record_hz`` (replayed afterwards)."""
    import numpy as np

    from dualarm_hil.realtime.plant_host import PlantHost, StateSampler

    host = PlantHost(system.plant, block, follow=follow)
    sampler = StateSampler(system.plant, period_ns=int(round(1e9 / cfg.record_hz)))
    hosted = Hosted()
    hosted.components.append((sampler, {"priority": -2, "can_node": False}))  # before the plant, as lockstep
    hosted.components.append((host, {"priority": -1, "can_node": host.can_node}))
    if host.follower is not None:
        hosted.accept_ids |= set(host.follower.ids)

    def report(out: Path | None) -> dict[str, Any]:
        sampler.step(system.plant.t_ns, [])
        raw = sampler.table()
        rep: dict[str, Any] = {"t_ns": system.plant.t_ns, "rows": len(raw), "drives_applied": host.drives_applied,
                               "contended_reads": sum(h.contended for h in [*block.joint_drive, *block.wheel_drive]),
                               "followed": list(host.follower.joints) if host.follower else [],
                               "followed_frames": host.follower.frames if host.follower else 0,
                               **plant_report(system.plant)}
        if out is not None:
            path = out / "plant_samples.npy"
            np.save(path, raw)
            rep["samples"] = str(path)
        return {"plant": rep}

    hosted.reporters.append(report)
    return hosted


class PlannerJobs:
    """Wall-clock timing of the planner's two jobs per cycle: SYNC at t_k and the commands at t_k + compute.

    Which job a step is, the planner's declared jobs say (`PlannerNode.jobs`: ``sync`` and ``plan``, one each per
    cycle); this only times them."""

    def __init__(self, jobs: Sequence[Job]) -> None:
        by_name = {job.name: job for job in jobs}
        if "sync" not in by_name or "plan" not in by_name:
            raise ValueError(f"the planner declares no sync and plan jobs: {sorted(by_name)}")
        self.sync, self.plan = by_name["sync"], by_name["plan"]
        self.cycle_ns = self.sync.period_ns
        #: cycle -> [SYNC step start − release, commands on the bus − planning release, the planning step's own
        #: duration (start to commands on the bus)] (ns)
        self.jobs: dict[int, list[int | None]] = {}

    def observe(self, release_ns: int, release_mono_ns: int, start_ns: int, end_ns: int) -> None:
        """An executor ``after_step`` hook."""
        k = release_ns // self.cycle_ns
        if self.sync.due(release_ns):
            self.jobs[k] = [start_ns - release_mono_ns, None, None]
        if self.plan.due(release_ns) and k in self.jobs:
            self.jobs[k][1] = end_ns - release_mono_ns
            self.jobs[k][2] = end_ns - start_ns


def host_planner(system: Any) -> Hosted:
    """The 4 Hz planner node, with the timing of its SYNC and command jobs."""
    planner = system.planner
    jobs = PlannerJobs(planner.jobs())

    def report(_out: Path | None) -> dict[str, Any]:
        cycles = sorted(jobs.jobs)
        return {"PLANNER": {**planner_report(planner), "jobs": [jobs.jobs[k] for k in cycles], "job_cycles": cycles}}

    # its urgent releases (SYNC and plan) the executor takes from the planner's declared jobs
    return Hosted([(planner, {"priority": -1, "after_step": jobs.observe})], ["PLANNER"], set(), [report])


def host_sensors(system: Any, block: WireBlock, now_ns: NowFn) -> Hosted:
    """Cameras and GNC (reading a mirror of the plant state), the reaction-wheel and end-effector controllers."""
    from dualarm_hil.realtime.plant_host import StateMirror
    from dualarm_hil.robot.params import ARMS

    mirror = StateMirror(system.plant, block, sync_id=system.gnc.codec.frame_id("SYNC"))
    system.rwc.wheels = tuple(SharedWheelWire(block, j, now_ns) for j in range(block.layout.wheels))
    for k, arm in enumerate(ARMS):
        system.eecs[arm].gripper = SharedGripperWire(block, k, now_ns)
    nodes = [*system.cameras.values(), system.gnc, system.rwc, *system.eecs.values()]
    hosted = Hosted([(mirror, {"priority": -1, "offset_ns": SENSORS_OFFSET_NS})], [n.name for n in nodes])
    hosted.components += [(n, {"offset_ns": SENSORS_OFFSET_NS}) for n in nodes]

    def report(_out: Path | None) -> dict[str, Any]:
        return {**sensor_reports(system), "state-mirror": {"updates": mirror.updates}}

    hosted.reporters.append(report)
    return hosted
