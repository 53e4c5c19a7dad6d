"""The summary table `run` prints after a run, lockstep or real time, its bus-latency table, and its exit status."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

#: `dualarm-hil run`'s exit statuses (README, `run --help`).
EXIT_CAPTURED, EXIT_ERROR, EXIT_USAGE, EXIT_NO_CAPTURE, EXIT_FAULT_STOP, EXIT_INTERRUPTED = 0, 1, 2, 3, 4, 130
EXIT_STATUS_HELP = ("exit status: 0 captured (also with one arm, after a fault, with --fault-reaction degrade), "
                    "3 ended without capture (t_max reached), 4 stopped on a detected fault (ESTOP), 1 error (the "
                    "run failed), 2 bad usage, 130 interrupted (SIGINT or SIGTERM: the run folder is written all "
                    "the same)")


def exit_status(summary: dict[str, Any]) -> int:
    """The exit status of a finished run, lockstep or real time; a failed run's error goes to stderr."""
    if summary["status"] == "interrupted":
        return EXIT_INTERRUPTED
    if summary["status"] == "failed":
        print(f"dualarm-hil run: error: {summary['error']}", file=sys.stderr)
        return EXIT_ERROR
    if summary["status"] == "fault_stop":
        return EXIT_FAULT_STOP
    return EXIT_CAPTURED if summary["captured"] or summary.get("captured_degraded") else EXIT_NO_CAPTURE


def _fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return "—"
    if isinstance(v, list):
        return "[" + ", ".join(f"{x:+.{digits}f}" for x in v) + "]"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


#: Error-passive nodes the bus-errors row names (the most often error-passive first).
PASSIVE_NODES_SHOWN = 3


def _recovered(t: float | None) -> str:
    return "not recovered" if t is None else f"recovered {t:.2f} s"


def bus_errors_line(section: dict[str, Any]) -> str:
    """The bus-errors row: error frames, bus-off per node, error-passive entries, frames dropped; "none".

    e.g. "37 error frames; JC_A3 bus-off at 10.02 s (recovered 10.03 s); PLANNER error-passive 2×"; a node that
    went bus-off more than once shows the count and its first and last bus-off."""
    n = section.get("error_frames", 0)
    parts = [f"{n} error frame{'' if n == 1 else 's'}"] if n else []
    by_node: dict[str, list[dict[str, Any]]] = {}
    for e in section.get("bus_off_events", []):
        by_node.setdefault(e["node"], []).append(e)
    for node, events in by_node.items():
        first, last = events[0], events[-1]
        if len(events) == 1:
            parts.append(f"{node} bus-off at {first['t_s']:.2f} s ({_recovered(first['recovered_t_s'])})")
        else:
            parts.append(f"{node} bus-off {len(events)}× (first at {first['t_s']:.2f} s, "
                         f"{_recovered(first['recovered_t_s'])}; last at {last['t_s']:.2f} s, "
                         f"{_recovered(last['recovered_t_s'])})")
    passive = sorted(((r["error_passive_entries"], node) for node, r in section.get("nodes", {}).items()
                      if r["error_passive_entries"]), key=lambda e: -e[0])
    parts += [f"{node} error-passive {n}×" for n, node in passive[:PASSIVE_NODES_SHOWN]]
    if len(passive) > PASSIVE_NODES_SHOWN:
        parts.append(f"{len(passive) - PASSIVE_NODES_SHOWN} more nodes error-passive (summary.json)")
    if section.get("frames_dropped_bus_off"):
        parts.append(f"{section['frames_dropped_bus_off']} frames dropped while their sender was bus-off")
    text = "; ".join(parts) or "none"
    return text if section.get("modelled") else f"{text} (counters not measured)"


def capture_analysis_rows(summary: dict[str, Any]) -> list[tuple[str, str]]:
    """The row that says what decided the capture time: each arm's time into its box, and the critical arm."""
    ca = summary.get("capture_analysis")
    if not ca or not ca["in_box_time_by_arm_s"]:
        return []
    times = ", ".join(f"arm-{k} {'never' if t is None else f'{t:.2f}'}"
                      for k, t in ca["in_box_time_by_arm_s"].items())
    critical = f"   (critical: arm-{ca['critical_arm']})" if ca["critical_arm"] else ""
    return [("first in capture box [s]", times + critical)]


def print_summary(summary: dict[str, Any], out: Path | None, console) -> None:
    """The human-readable summary table of a run."""
    from rich.markup import escape
    from rich.table import Table

    t = Table(title=f"capture run — case {summary['case']} ({summary['status']})", show_header=False)
    t.add_column("what", style="bold")
    rows: list[tuple[str, str]] = []
    t.add_column("value")
    cap = summary["capture_time_by_arm_s"]
    rows.append(("captured", "[green]yes[/green]" if summary["captured"] else
                 "[yellow]with one arm (degraded after a fault)[/yellow]" if summary.get("captured_degraded")
                 and set(cap) != set(summary.get("config", {}).get("mission_arms", ())) else "[red]no[/red]"))
    by_arm = "   (" + ", ".join(f"arm-{k} {v:.2f}" for k, v in cap.items()) + ")" if cap else ""
    rows.append(("capture time [s]", _fmt(summary["capture_time_s"]) + by_arm))
    rows += capture_analysis_rows(summary)
    rtf = summary["real_time_factor"]
    rows.append(("simulated / wall [s]", f"{summary['sim_time_s']:.2f} / {summary['wall_time_s']:.2f}"
                 + (f"   (×{rtf:.1f} real time)" if rtf else "")))
    rows.append(("base CM change [m]", _fmt(summary["base_position_change_m"])))
    rows.append(("base attitude change [°] (z-y-x)", _fmt(summary["base_attitude_change_deg"], 3)))
    rows.append(("max base CM deviation [m]", _fmt(summary["max_base_position_deviation_m"])))
    rows.append(("max base attitude deviation [°]", _fmt(summary["max_base_attitude_deviation_deg"])))
    rows.append(("reaction-wheel torque [N·m]", _fmt(summary["rw_torque_nm"], 3)))
    md = summary["momentum_drift"]
    rows.append(("momentum drift (lin, ang)", f"{_fmt(md['linear'], 3)} kg·m/s, {_fmt(md['angular'], 3)} N·m·s"))
    fr = summary["frames"]
    rows.append(("frames sent / rejected", f"{fr['sent']} / {fr['rejected']}"))
    if fr.get("lost"):
        rows.append(("frames lost on the bus", str(fr["lost"])))
    if fr.get("bus_off"):
        rows.append(("frames dropped (sender bus-off)", f"[red]{fr['bus_off']}[/red]"))
    stale = summary["planner"]["stale_inputs"]
    rows.append(("stale planner inputs", ", ".join(f"{k}×{v}" for k, v in stale.items()) or "none"))
    if summary.get("jc_safe_hold"):
        causes = ", ".join(f"{k} ×{v}" for k, v in summary["jc_safe_hold_causes"].items())
        at_end = summary["jc_safe_hold_at_end"]
        rows.append(("JC SAFE_HOLD entries", f"[red]{summary['jc_safe_hold']}[/red] ({causes}); "
                     + (f"[red]still in it: {', '.join(at_end)}[/red]" if at_end else "all reset by the planner")))
    rows += fault_rows(summary)
    if "bus_errors" in summary:
        line = bus_errors_line(summary["bus_errors"])
        rows.append(("bus errors", line if line.startswith("none") else f"[red]{escape(line)}[/red]"))
    bus = summary.get("bus", {})
    if bus.get("model") == "bit-level":
        load = bus["load_pct"]
        rows.append(("bus", f"{bus['bitrate'] / 1e3:g} kbit/s, {bus['queue_policy']} queues, load "
                     f"{_fmt(load['mean_pct'], 3)} % (max {_fmt(load['max_per_cycle_pct'], 3)} % per cycle)"))
        w = bus["worst_response_to_wcrt"]
        ok = "[green]yes[/green]" if bus["all_within_wcrt"] else "[red]no[/red]"
        rows.append(("measured response ≤ WCRT", f"{ok}   (worst {w['frame']}: {w['ratio']:.2f} of its WCRT)"))
    elif bus:
        rows.append(("bus", f"ideal channel, {bus['latency_us']:g} µs latency"))
    if summary["error"]:
        rows.append(("error", f"[red]{summary['error']}[/red]"))
    if out is not None:
        rows.append(("run folder", str(out)))
    for label, value in rows:
        t.add_row(escape(label), value)
    console.print(t)
    if bus.get("model") == "bit-level":
        console.print(latency_table(bus))


def fault_rows(summary: dict[str, Any]) -> list[tuple[str, str]]:
    """The table's rows on faults: what was injected, what supervision found and did, and the safety verdict
    (nothing on a run with neither an injected nor a detected fault)."""
    faults, safety = summary.get("faults") or {}, summary.get("safety") or {}
    injected, detected = faults.get("injected", []), faults.get("detected", [])
    if not injected and not detected:
        return []
    rows = [("outcome", summary.get("outcome", "—"))]
    if injected:
        rows.append(("faults injected", ", ".join(f["spec"] for f in injected)))
    shown = [f"{d['node']} {d['kind']} at {d['t_s']:.2f} s"
             + (f" ({d['latency_s']:.2f} s after onset)" if d.get("latency_s") is not None else "")
             + ("" if d.get("by", "PLANNER") == "PLANNER" else f" by {d['by']}") for d in detected[:4]]
    more = f" and {len(detected) - 4} more" if len(detected) > 4 else ""
    rows.append(("faults detected", "[red]" + "; ".join(shown) + more + "[/red]" if detected else "[red]none[/red]"))
    if faults.get("stopped_s") is not None:
        rows.append(("reaction", f"ESTOP at {faults['stopped_s']:.2f} s"))
    elif faults.get("held_arms"):
        rows.append(("reaction", f"arm {', '.join(faults['held_arms'])} held, the mission went on (degraded)"))
    rate = safety.get("max_live_joint_rate_after_reaction_rad_s")
    verdict = "[red]UNSAFE[/red]" if safety.get("unsafe") else "[green]safe[/green]"
    rows.append(("safety", f"{verdict}: joint limit exceeded by {safety.get('max_limit_violation_rad', 0.0):.3g} rad; "
                 f"live joints {'—' if rate is None else f'{rate:.2g} rad/s'} after the reaction"))
    return rows


def latency_table(bus: dict[str, Any]):
    """Measured latencies per frame class (µs), and the worst measured response beside its WCRT."""
    from rich.table import Table

    t = Table(title="bus latency by frame class [µs]; summary.json has every frame")
    for col in ("class", "delivered", "queueing mean/max", "transmission mean/max", "end-to-end mean/p99/max",
                "worst response/WCRT"):
        t.add_column(col, justify="left" if col == "class" else "right")

    def stat(s: dict[str, float | None], keys: tuple[str, ...] = ("mean", "max")) -> str:
        return "—" if s["mean"] is None else "/".join(f"{s[k]:.0f}" for k in keys)

    for cls, c in bus["classes"].items():
        frames = [f for f in bus["frames"].values() if f["class"] == cls and f["response_us"]["max"] is not None]
        worst = max(frames, key=lambda f: f["response_us"]["max"] / (f["wcrt_us"] or float("inf")), default=None)
        wc = "—" if worst is None or worst["wcrt_us"] is None else \
            f"{worst['response_us']['max']:.0f}/{worst['wcrt_us']:.0f} {worst['id']}"
        t.add_row(cls, f"{c['delivered']}/{c['sent']}", stat(c["queueing_us"]), stat(c["transmission_us"]),
                  stat(c["latency_us"], ("mean", "p99", "max")), wc)
    return t
