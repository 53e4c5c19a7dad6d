"""The summary's ``bus_errors`` section: error frames, per-node error counters and states, bus-off events.

A lockstep run on the bit-level bus model knows every node's TEC, REC and state (`bus.busmodel_errors`), so its
section is ``modelled``. The ideal channel has no errors, and a real-time run's counters live in the CAN
controllers, out of reach: there the section says ``"modelled": false`` and gives only the error frames the
receivers saw (python-can's ``is_error_frame``), or 0.
"""

from __future__ import annotations

from typing import Any

from dualarm_hil.bus.busmodel import BusModel
from dualarm_hil.bus.busmodel_errors import NodeErrorReport


def node_entry(r: NodeErrorReport) -> dict[str, Any]:
    """One node's figures for summary.json (times in seconds of run time)."""
    return {"state": r.state.value, "tec": r.tec, "rec": r.rec, "tec_max": r.tec_max, "rec_max": r.rec_max,
            "tx_errors": r.tx_errors, "rx_errors": r.rx_errors, "error_passive_entries": r.error_passive_entries,
            "error_passive_s": r.error_passive_ns / 1e9, "bus_off": r.bus_off_count,
            "recoveries": len(r.recovered_ns), "frames_dropped": r.frames_dropped}


def modelled_bus_errors(bus: BusModel) -> dict[str, Any]:
    """The section of a run on the bus model: only the nodes with anything non-zero; bus-off events in time
    order, ``recovered_t_s`` None for a node still bus-off at the end."""
    reports = [r for r in bus.error_reports().values() if r.eventful]
    events = sorted(({"node": r.node, "t_s": t / 1e9,
                      "recovered_t_s": r.recovered_ns[i] / 1e9 if i < len(r.recovered_ns) else None}
                     for r in reports for i, t in enumerate(r.bus_off_ns)), key=lambda e: (e["t_s"], e["node"]))
    return {"modelled": True, "error_frames": bus.error_frames, "recovery": bus.bus_off_recovery,
            "frames_dropped_bus_off": sum(r.frames_dropped for r in reports),
            "nodes": {r.node: node_entry(r) for r in reports}, "bus_off_events": events}


def unmodelled_bus_errors(error_frames_seen: int = 0, *, why: str = "real CAN controllers: their error "
                          "counters are not on the wire") -> dict[str, Any]:
    """The section where no counters are known: the error frames seen (0 if none were reported), and why."""
    return {"modelled": False, "error_frames": int(error_frames_seen), "why": why, "nodes": {},
            "bus_off_events": []}
