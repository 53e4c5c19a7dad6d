"""The planner as a CAN node, fed synthetic frames: its schedule, input handling, recovery and capture."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm_hil.bus import Codec, Decoded
from dualarm_hil.planner.node import JOINTS, PlannerConfig, PlannerNode
from dualarm_hil.planner.supervision import SupervisionConfig
from dualarm_hil.robot.kinematics import robot_fk
from dualarm_hil.robot.params import build_robot
from dualarm_hil.robot.rotations import euler_zyx_from_matrix
from dualarm_hil.robot.summary import handle_relative_pose

MS = 1_000_000
SENDERS = {name: Codec(node=name) for name in
           [f"JC_{j}" for j in JOINTS] + ["GNC", "CAM_A", "CAM_B"]}
LISTENER = Codec(check_counters=False)  # many planners start their counters afresh here
#: These tests feed the planner hand-made frames of a few nodes with constant counters: supervision, which
#: would take that for lost and frozen nodes, is tested on its own (tests/test_supervision.py).
UNSUPERVISED = SupervisionConfig(enabled=False)


def config(**kw) -> PlannerConfig:
    """A planner configuration without supervision."""
    return PlannerConfig(supervision=UNSUPERVISED, **kw)


def stamp(msg, t_ns):
    msg.timestamp = t_ns / 1e9
    return msg


def inputs(robot, t_ns, *, state=2, theta=None, skip=(), cam_offset=None):
    """Telemetry, GNC and camera frames describing the robot at rest at Θ (default Θ0), received at t_ns."""
    theta = robot.theta0 if theta is None else theta
    frames = []
    for i, j in enumerate(JOINTS):
        if f"JC_TLM_{j}" in skip:
            continue
        frames.append(SENDERS[f"JC_{j}"].encode(f"JC_TLM_{j}", {
            "Angle": float(theta[i]), "Rate": 0.0, "Torque": 0.0, "State": state if j == "A2" else 2,
            "FaultWatchdog": int(state == 3 and j == "A2"), "FaultE2E": 0, "FaultSetpoint": 0, "FaultTorqueSat": 0,
            "FaultTracking": 0, "FaultEStop": 0, "FaultEncoder": 0, "Alive": 0}))
    frames.append(SENDERS["GNC"].encode("GNC_ATT", {"Yaw": 0.0, "Pitch": 0.0, "Roll": 0.0, "Valid": 1, "Seq": 0}))
    frames.append(SENDERS["GNC"].encode("GNC_RATE", {"RateX": 0.0, "RateY": 0.0, "RateZ": 0.0, "Valid": 1,
                                                     "Seq": 0}))
    fk = robot_fk(robot, np.zeros(3), np.eye(3), theta)
    for k in "ab":
        if f"CAM_{k.upper()}" in skip:
            continue
        r_eh, A_eh = handle_relative_pose(robot, fk.arms[k].p_e, fk.arms[k].A_e, k)
        if cam_offset is not None:
            r_eh, A_eh = cam_offset, np.eye(3)
        e = euler_zyx_from_matrix(A_eh)
        cam = SENDERS[f"CAM_{k.upper()}"]
        frames.append(cam.encode(f"CAM_{k.upper()}_POS", {"RelPosX": r_eh[0], "RelPosY": r_eh[1],
                                                          "RelPosZ": r_eh[2], "Seq": 0, "Valid": 1, "Age": 0.01}))
        frames.append(cam.encode(f"CAM_{k.upper()}_ATT", {"RelYaw": e[0], "RelPitch": e[1], "RelRoll": e[2],
                                                          "Seq": 0, "Age": 0.01}))
    return [stamp(f, t_ns) for f in frames]


def decoded(frames):
    out = [LISTENER.decode(f) for f in frames]
    assert all(isinstance(d, Decoded) for d in out)
    return out


@pytest.fixture
def robot():
    return build_robot("dual")


def test_sync_opens_each_cycle_and_commands_follow_after_the_compute_time(robot):
    node = PlannerNode(robot, config(compute_ns=40 * MS))
    out0 = decoded(node.step(0, []))
    assert [d.name for d in out0 if d.name != "HB_PLANNER"] == ["SYNC"]
    assert node.step(10 * MS, inputs(robot, 5 * MS)) == []
    cmds = decoded(node.step(40 * MS, []))
    names = sorted(d.name for d in cmds)
    assert names == sorted(f"JC_CMD_{j}" for j in JOINTS)
    assert all(d.values["Mode"] == 1 for d in cmds)
    np.testing.assert_allclose([d.values["AngleSetpoint"] for d in cmds],
                               robot.theta0 + np.array([d.values["RateSetpoint"] for d in cmds]) * 0.25, atol=1e-5)
    assert decoded(node.step(250 * MS, []))[0].name == "SYNC"


def test_missing_telemetry_sends_no_commands_and_is_counted(robot):
    node = PlannerNode(robot, config())
    node.step(0, [])
    node.step(10 * MS, inputs(robot, 5 * MS, skip=("JC_TLM_B3",)))
    assert node.step(40 * MS, []) == []
    assert node.stats.missing["JC_TLM_B3"] == 1


def test_an_old_camera_frame_is_used_and_counted_as_stale(robot):
    node = PlannerNode(robot, config())
    node.step(0, inputs(robot, 0))
    node.step(40 * MS, [])
    later = inputs(robot, 990 * MS, skip=("CAM_A", "CAM_B"))
    node.step(1000 * MS, later)
    cmds = decoded(node.step(1040 * MS, []))
    assert len([d for d in cmds if d.name.startswith("JC_CMD_")]) == 12
    assert node.stats.stale["CAM_A"] == 1 and node.stats.stale["CAM_B"] == 1
    assert node.stats.max_age_ms["CAM_A"] > 1000


def test_a_jc_in_safe_hold_is_reset_and_replanned_from_where_it_stands(robot):
    node = PlannerNode(robot, config())
    node.step(0, [])
    theta = robot.theta0.copy()
    theta[1] += 0.01  # A2 stopped 10 mrad away from the plan
    node.step(10 * MS, inputs(robot, 5 * MS, state=3, theta=theta))
    cmds = {d.name: d for d in decoded(node.step(40 * MS, []))}
    a2 = cmds["JC_CMD_A2"]
    assert a2.values["Mode"] == 3 and a2.values["RateSetpoint"] == 0.0
    assert a2.values["AngleSetpoint"] == pytest.approx(theta[1], abs=2e-6)
    assert cmds["JC_CMD_A1"].values["Mode"] == 1
    assert node.stats.resets["A2"] == 1


def test_both_arms_in_their_boxes_close_both_grippers_and_hold(robot):
    node = PlannerNode(robot, config(capture_policy="together"))
    node.step(0, [])
    node.step(10 * MS, inputs(robot, 5 * MS, cam_offset=np.array([0.005, 0.0, 0.0])))
    out = {d.name: d for d in decoded(node.step(40 * MS, []))}
    assert out["GRIPPER_CMD_A"].values["Command"] == 2 and out["GRIPPER_CMD_B"].values["Command"] == 2
    assert out["JC_CMD_A1"].values["Mode"] == 2 and out["JC_CMD_B6"].values["Mode"] == 2
    assert node.done and set(node.captured) == {"a", "b"}


def test_one_arm_in_its_box_waits_for_the_other_when_capturing_together(robot):
    node = PlannerNode(robot, config(capture_policy="together"))
    node.step(0, [])
    frames = inputs(robot, 5 * MS)
    near = inputs(robot, 5 * MS, cam_offset=np.array([0.005, 0.0, 0.0]))
    frames = [f for f in frames if not LISTENER.name_of(f.arbitration_id).startswith("CAM_A")] + \
             [f for f in near if LISTENER.name_of(f.arbitration_id).startswith("CAM_A")]
    node.step(10 * MS, frames)
    names = {d.name for d in decoded(node.step(40 * MS, []))}
    assert "GRIPPER_CMD_A" not in names and not node.captured


def test_bad_planner_settings_are_refused_with_the_reason():
    with pytest.raises(ValueError, match="compute time"):
        PlannerConfig(compute_ns=300 * MS)
    with pytest.raises(ValueError, match="capture_policy"):
        PlannerConfig(capture_policy="never")


def test_the_plan_reuses_the_work_prepared_from_the_same_inputs_and_redoes_it_when_they_change(robot):
    node = PlannerNode(robot, config(compute_ns=40 * MS))
    node.step(0, [])
    node.step(10 * MS, inputs(robot, 5 * MS))
    node.step(40 * MS, [])  # cycle 0 plans from scratch: r_g of Eq. (38) is fixed there
    assert node.stats.planned == 1 and node.stats.prepared_used == 0
    node.step(250 * MS, [])
    node.step(260 * MS, inputs(robot, 255 * MS))  # this cycle's telemetry and GNC: FK and factorisation made now
    assert node._prepared is not None and node._prepared[0] == 250 * MS
    assert set(node._estimates) == {"a", "b"}  # both cameras' measurements paired and filtered ahead too
    node.step(290 * MS, [])
    assert node.stats.planned == 2 and node.stats.prepared_used == 1 and node.stats.estimates_prepared_used == 2
    node.step(500 * MS, [])
    node.step(510 * MS, inputs(robot, 505 * MS))
    late = [f for f in inputs(robot, 520 * MS, theta=robot.theta0 + 1e-3) if f.arbitration_id ==
            SENDERS["JC_A1"].frame_id("JC_TLM_A1")]
    node.step(520 * MS, late)  # a newer A1 sample after the preparation: the plan must not use stale work
    node.step(540 * MS, [])
    assert node.stats.planned == 3 and node.stats.prepared_used == 1
    assert node.stats.estimates_prepared_used == 2  # paired with the FK the plan made afresh: filtered afresh


def test_an_estimate_prepared_from_an_estimator_that_changed_since_is_not_adopted(robot):
    node = PlannerNode(robot, config(compute_ns=40 * MS))
    node.step(0, [])
    node.step(10 * MS, inputs(robot, 5 * MS))
    node.step(40 * MS, [])
    node.step(250 * MS, [])
    node.step(260 * MS, inputs(robot, 255 * MS))
    est = node.estimators["a"]
    est.update(est.t + 0.1, est.x[:3], est.A)  # what the prepared copy started from is gone
    node.step(290 * MS, [])
    assert node.stats.prepared_used == 1 and node.stats.estimates_prepared_used == 1  # arm b's only


def test_preparing_before_the_release_changes_no_frame_of_a_lockstep_run(monkeypatch, tmp_path):
    import hashlib

    from dualarm_hil.system.config import RunConfig
    from dualarm_hil.system.lockstep_run import run_capture

    def run(out, prepare):
        if not prepare:
            monkeypatch.setattr(PlannerNode, "_prepare", lambda self, t_ns: None)
            monkeypatch.setattr(PlannerNode, "_prepare_estimates", lambda self: None)
        result = run_capture(RunConfig(case="dual", t_max_s=3.0), out_dir=out, plots=False)
        monkeypatch.undo()
        return result.system.planner.stats, hashlib.sha256((out / "bus.log").read_bytes()).hexdigest()

    with_prep, log_with = run(tmp_path / "prepared", True)
    without, log_without = run(tmp_path / "not-prepared", False)
    assert with_prep.prepared_used == with_prep.planned - 1 > 0 and without.prepared_used == 0
    assert with_prep.estimates_prepared_used > 0 and without.estimates_prepared_used == 0
    assert log_with == log_without


def test_the_planner_declares_sync_and_plan_per_cycle_and_says_which_is_due(robot):
    from dualarm_hil.component import Job

    cfg = config(cycle_ns=250 * MS, compute_ns=40 * MS)
    node = PlannerNode(robot, cfg)
    assert node.jobs() == (Job("sync", 250 * MS, 0, urgent=True), Job("plan", 250 * MS, 40 * MS, urgent=True),
                           Job("heartbeat", 1000 * MS, 0))
    assert node.jobs_at(0) == ("sync", "heartbeat") and node.jobs_at(250 * MS) == ("sync",)
    assert node.jobs_at(40 * MS) == ("plan",) and node.jobs_at(290 * MS) == ("plan",)
    assert node.jobs_at(1 * MS) == () and node.jobs_at(39 * MS) == () and node.jobs_at(251 * MS) == ()
    # every tick the planner sends on is one of its declared jobs; the others only take in what arrived
    for t in range(0, 1001 * MS, MS):
        out = node.step(t, inputs(robot, t) if t % (125 * MS) == 10 * MS else [])
        assert bool(out) == bool(node.jobs_at(t)), t
    # no compute time: SYNC and the plan share the cycle start
    assert PlannerNode(robot, config(compute_ns=0)).jobs_at(500 * MS) == ("sync", "plan")
