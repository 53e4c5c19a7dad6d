"""NodeBase, the plumbing every emulated node shares: its heartbeat, its acceptance filter and SYNC tracking."""

from __future__ import annotations

from test_nodes_controllers import corrupt_crc, planner_codec, sync

from dualarm_hil.bus import Codec, E2ESender
from dualarm_hil.nodes.common import HEARTBEAT_PERIOD_NS, OPERATIONAL, NodeBase

MS = 1_000_000


def node() -> NodeBase:
    return NodeBase("RWC", period_ns=5 * MS, codec=Codec(node="RWC"))


def test_the_heartbeat_goes_out_once_per_period_on_the_period_grid() -> None:
    n = node()
    sent = {t: n.heartbeat(t) for t in (0, 5 * MS, 995 * MS, 1000 * MS, 2300 * MS, 2305 * MS, 3000 * MS)}
    assert [t for t, hb in sent.items() if hb] == [0, 1000 * MS, 2300 * MS, 3000 * MS]  # a late tick at 2.3 s sends
    # one, and the next is due at 3.0 s, not 3.3 s: the grid of HEARTBEAT_PERIOD_NS (1 s) holds
    assert HEARTBEAT_PERIOD_NS == 1000 * MS
    (hb,) = sent[0]
    values = Codec(node="PLANNER").decode(hb).values
    assert values["State"] == OPERATIONAL and values["FaultActive"] == 0 and hb.timestamp == 0.0


def test_decode_all_filters_frames_for_others_drops_bad_ones_and_records_the_last_sync() -> None:
    n = node()
    planner = planner_codec()
    rw_cmd = E2ESender(planner, "RW_CMD")
    good = rw_cmd.encode({"SpeedSetpointX": 1.0, "SpeedSetpointY": 0.0, "SpeedSetpointZ": 0.0}, timestamp=0.010)
    bad = corrupt_crc(rw_cmd.encode({"SpeedSetpointX": 2.0, "SpeedSetpointY": 0.0, "SpeedSetpointZ": 0.0},
                                    timestamp=0.011), n.codec, "RW_CMD")
    not_mine = E2ESender(planner, "GRIPPER_CMD_A").encode({"Command": "CLOSE", "ForceLimit": 10.0}, timestamp=0.012)
    out = n.decode_all([sync(250 * MS, cycle=7), good, bad, not_mine])
    assert [(d.name, t) for d, t in out] == [("SYNC", 250 * MS), ("RW_CMD", 10 * MS)]
    assert n.filtered == 1 and n.codec.rejections == {"bad_crc": 1}
    assert n.last_sync_cycle == 7 and n.last_sync_ns == 250 * MS
