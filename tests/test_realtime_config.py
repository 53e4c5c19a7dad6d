"""Real-time run configuration: bus options by python-can's rules, config files, joint lists, process plans."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dualarm_hil.realtime.configs import (
    ConfigFileError,
    jc_config_from_dict,
    jc_config_to_dict,
    read_jc_configs,
    run_config_from_dict,
)
from dualarm_hil.realtime.launcher import process_plan
from dualarm_hil.realtime.roles import jc_offset_ns, parse_joints
from dualarm_hil.realtime.transport import UDP_GROUP, BusError, node_ids, resolve_bus
from dualarm_hil.system.config import RunConfig
from firmware_sim import JCConfig, PidGains


@pytest.fixture
def no_can_env(monkeypatch, tmp_path):
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.canrc of the developer's
    monkeypatch.chdir(tmp_path)
    return tmp_path


def net(tmp_path: Path, *names: str) -> Path:
    d = tmp_path / "sys-class-net"
    d.mkdir(exist_ok=True)
    for n in names:
        (d / n).mkdir()
    return d


def test_default_bus_is_vcan0_when_the_host_has_it_and_says_why(no_can_env):
    spec = resolve_bus(sys_class_net=net(no_can_env, "lo", "vcan0"))
    assert (spec.interface, spec.channel) == ("socketcan", "vcan0")
    assert "vcan0 exists" in spec.describe()


def test_default_bus_is_udp_multicast_without_vcan0_and_says_why(no_can_env):
    spec = resolve_bus(sys_class_net=net(no_can_env, "lo", "eth0"))
    assert (spec.interface, spec.channel) == ("udp_multicast", UDP_GROUP)
    assert "no vcan0" in spec.describe()


def test_udp_multicast_stays_on_this_host_unless_a_hop_limit_is_given(no_can_env):
    default = resolve_bus(sys_class_net=net(no_can_env, "lo", "eth0"))
    explicit = resolve_bus("udp_multicast")
    for spec in (default, explicit):
        assert spec.kwargs["hop_limit"] == 0 and "host-local: hop_limit=0" in spec.describe()
        assert spec.cli_args()[-2:] == ["--bus-kwargs", "hop_limit=0"]
    given = resolve_bus("udp_multicast", bus_kwargs={"hop_limit": 1})
    assert given.kwargs["hop_limit"] == 1 and "host-local" not in given.describe()
    assert "hop_limit" not in resolve_bus("virtual", "x").kwargs


def test_explicit_options_beat_the_environment_which_beats_the_default(no_can_env, monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "envchan")
    monkeypatch.setenv("CAN_BITRATE", "250000")
    env = resolve_bus(sys_class_net=net(no_can_env, "vcan0"))
    assert (env.interface, env.channel, env.bitrate) == ("virtual", "envchan", 250000)
    assert "CAN_INTERFACE" in env.reason
    explicit = resolve_bus("udp_multicast", UDP_GROUP, bitrate=500000, bus_kwargs={"port": 45000})
    assert (explicit.interface, explicit.channel, explicit.bitrate, explicit.kwargs) == \
        ("udp_multicast", UDP_GROUP, 500000, {"port": 45000, "hop_limit": 0})
    assert explicit.cli_args() == ["--interface", "udp_multicast", "--channel", UDP_GROUP, "--bitrate", "500000",
                                   "--bus-kwargs", "hop_limit=0", "port=45000"]
    # as in python-can (can.util.load_config), what is not given explicitly still comes from the environment
    assert resolve_bus("udp_multicast").channel == "envchan"


def test_a_python_can_config_file_is_read(no_can_env):
    cfg = no_can_env / "can.ini"
    cfg.write_text("[default]\ninterface = virtual\nchannel = fromfile\nbitrate = 125000\n")
    spec = resolve_bus(config_file=cfg, sys_class_net=net(no_can_env, "vcan0"))
    assert (spec.interface, spec.channel, spec.bitrate) == ("virtual", "fromfile", 125000)
    assert "config file" in spec.reason
    with pytest.raises(BusError, match="does not exist"):
        resolve_bus(config_file=no_can_env / "missing.ini")


def test_bad_bus_options_are_named(no_can_env):
    with pytest.raises(BusError, match="nosuchbus"):
        resolve_bus("nosuchbus")
    with pytest.raises(BusError, match="bitrate"):
        resolve_bus("virtual", "x", bitrate=-5)


def test_run_config_round_trips_through_its_json(tmp_path):
    cfg = RunConfig(case="balance", seed=7, t_max_s=12.5, target_velocity=(0.01, 0.0, -0.002),
                    node_jitter_us=(("JC_A1", 3.0),), counter_tolerance=2)
    d = json.loads(json.dumps(cfg.as_dict()))
    assert run_config_from_dict(d) == cfg
    with pytest.raises(ConfigFileError, match="unknown RunConfig field"):
        run_config_from_dict({**d, "warp_drive": 1})
    with pytest.raises(ConfigFileError, match="t_max_s"):
        run_config_from_dict({**d, "t_max_s": -1})


def test_jc_config_round_trips_and_bad_files_are_named(tmp_path):
    cfg = JCConfig(gains=PidGains.for_inertia(12.0), torque_limit_nm=40.0, clock_drift_ppm=25.0)
    assert jc_config_from_dict(json.loads(json.dumps(jc_config_to_dict(cfg)))) == cfg
    path = tmp_path / "jc.json"
    path.write_text(json.dumps({"JC_A1": {**jc_config_to_dict(cfg), "gains": {"kp": 1, "bogus": 2}}}))
    with pytest.raises(ConfigFileError, match="gains"):
        read_jc_configs(path)
    path.write_text("{not json")
    with pytest.raises(ConfigFileError, match="not valid JSON"):
        read_jc_configs(path)


def test_joint_lists_are_parsed_and_bad_names_refused():
    assert parse_joints(None) == parse_joints("all") and len(parse_joints(None)) == 12
    assert parse_joints("a1, B6") == ["A1", "B6"]
    with pytest.raises(ValueError, match="C7"):
        parse_joints("A1,C7")
    with pytest.raises(ValueError, match="twice"):
        parse_joints("A1,A1")


def test_jcs_are_spread_over_their_period_after_the_plant_step():
    offsets = [jc_offset_ns(j) for j in parse_joints(None)]
    assert min(offsets) == 500_000 and max(offsets) == 4_500_000
    assert max(offsets.count(o) for o in set(offsets)) == 3  # at most three JCs wake in one millisecond


def test_node_ids_follow_the_dbc_senders_and_receivers():
    from dualarm_hil.bus import load_database

    db = load_database()
    sends, receives = node_ids(db, ["JC_A1"])
    assert {db.get_message_by_name(n).frame_id for n in ("JC_TLM_A1", "HB_JC_A1")} == sends
    assert {db.get_message_by_name(n).frame_id for n in ("SYNC", "ESTOP", "JC_CMD_A1")} <= receives
    assert db.get_message_by_name("JC_CMD_A2").frame_id not in receives


def test_process_plans_per_layout(tmp_path):
    spec = resolve_bus("udp_multicast", bus_kwargs={"port": 45001})
    per_node = process_plan("per-node", run_dir=tmp_path, shm="w", spec=spec, time_scale=1.0, t_max_s=10)
    assert [p.name for p in per_node][:3] == ["plant", "planner", "sensors"] and len(per_node) == 15
    jc = next(p for p in per_node if p.name == "jc-B3").argv
    assert jc[1:5] == ["-m", "firmware_sim", "--joint", "B3"] and "--jc-config" in jc and "--shm" in jc
    assert jc[jc.index("--interface") + 1] == "udp_multicast"
    assert float(jc[jc.index("--prepoll-us") + 1]) > 0  # JCs take frames in ahead of their ticks
    assert "--prepoll-us" not in next(p for p in per_node if p.name == "plant").argv
    grouped = process_plan("grouped", run_dir=tmp_path, shm="w", spec=spec, time_scale=2.0, t_max_s=10,
                           rt_priority=10)
    assert [p.name for p in grouped] == ["plant", "planner", "sensors", "jcs"]
    prio = {p.name: int(p.argv[p.argv.index("--rt-priority") + 1]) for p in grouped}
    assert prio["plant"] > prio["planner"] > prio["jcs"] > prio["sensors"]
    background = {p.name: int(p.argv[p.argv.index("--rt-priority-background") + 1])
                  for p in grouped if "--rt-priority-background" in p.argv}
    assert background == {"planner": prio["sensors"]}  # only its SYNC and plan jobs run above the JCs
    external = process_plan("compact", run_dir=tmp_path, shm="w", spec=spec, time_scale=1.0, t_max_s=10,
                            exclude=("planner", "A1"))
    assert [p.name for p in external] == ["plant", "sensors", "jcs"]
    assert external[0].argv[external[0].argv.index("--follow") + 1] == "A1"
    assert "A1" not in external[2].argv[external[2].argv.index("--joints") + 1].split(",")
    compact = process_plan("compact", run_dir=tmp_path, shm="w", spec=spec, time_scale=1.0, t_max_s=10)
    assert [p.name for p in compact] == ["plant", "planner+sensors", "jcs"]
    with pytest.raises(ValueError, match="layout"):
        process_plan("flat", run_dir=tmp_path, shm="w", spec=spec, time_scale=1.0, t_max_s=10)


def test_node_processes_take_python_cans_own_bus_flags(no_can_env):
    import argparse

    from dualarm_hil.realtime.node_main import add_node_arguments, bus_spec_from_args

    p = argparse.ArgumentParser()
    add_node_arguments(p)
    args = p.parse_args(["-i", "virtual", "-c", "bench", "-b", "500000", "--fd", "--bus-kwargs", "port=5"])
    spec = bus_spec_from_args(args)
    assert (spec.interface, spec.channel, spec.bitrate) == ("virtual", "bench", 500000)
    assert spec.kwargs == {"fd": True, "port": 5}
    default = "socketcan" if Path("/sys/class/net/vcan0").exists() else "udp_multicast"
    assert bus_spec_from_args(p.parse_args([])).interface == default  # nothing given anywhere: the default
