"""Machine stalls of a real-time run: windows in which every process was held past its releases at once.

From the lateness traces each process writes (``nodes/<process>.lateness.npz``): a process is *held* from a
release until the step starts, when that lateness exceeds ``threshold_ns``. A window in which every process of
the run, the plant included, was held at once is a *stall*: none of the loops could run. Under SCHED_FIFO the
plant outranks every other loop and its step is ~0.2 ms, so a stall there means the CPUs were taken from the run
(the hypervisor, or kernel work above the loops); under normal scheduling the run's own long steps can cause one.

The loop targets are then also judged on the cycles outside the stalls (each window widened by `MARGIN_NS`, or
a loop's own period if longer, for the releases it hit and the catch-up behind it), next to the strict verdict,
which stays the one in ``timing.targets``: this tells a miss of the schedule from a stop of the machine.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dualarm_hil.executors.timing import percentile
from dualarm_hil.realtime.diagnostics.deadlines import loop_targets, missed_deadline

Ints = NDArray[np.int64]
#: A process counts as held when a release waited longer than this (wall ns) for its step.
STALL_LATENESS_NS = 2_000_000
#: Resolution of the window search (wall ns).
BIN_NS = 100_000
#: Windows listed in the summary (the count and totals cover all).
LISTED = 20
#: A stall window is widened by this (or a loop's own period, if longer) on both sides when cycles are judged
#: outside it: the window search finds its start up to one JC period late, and the catch-up follows its end.
MARGIN_NS = 5_000_000


@dataclass(frozen=True)
class Trace:
    """One loop's cycles: release (wall ns since the epoch), lateness and step duration (wall ns)."""

    process: str
    name: str
    release_ns: Ints
    lateness_ns: Ints
    duration_ns: Ints
    period_wall_ns: int


def load_traces(nodes_dir: Path, time_scale: float = 1.0) -> list[Trace]:
    """Every loop trace under ``nodes_dir`` (``<process>.lateness.npz``, `node_main.write_traces`)."""
    traces = []
    for path in sorted(Path(nodes_dir).glob("*.lateness.npz")):
        process = path.name[: -len(".lateness.npz")]
        with np.load(path) as z:
            names = sorted({key.rsplit(".", 1)[0] for key in z.files})
            for name in names:
                lat = z[f"{name}.lateness_ns"].astype(np.int64)
                dur = z[f"{name}.duration_ns"].astype(np.int64) if f"{name}.duration_ns" in z.files \
                    else np.zeros_like(lat)
                first, period = int(z[f"{name}.first_release_ns"]), int(z[f"{name}.period_ns"])
                release = np.round((first + period * np.arange(len(lat), dtype=np.int64)) * time_scale)
                traces.append(Trace(process, name, release.astype(np.int64), lat, dur,
                                    int(round(period * time_scale))))
    return traces


def find_stalls(traces: list[Trace], threshold_ns: int = STALL_LATENESS_NS) -> list[tuple[int, int]]:
    """The windows ``(start, end)`` (wall ns since the epoch) in which every process was held at once."""
    processes = sorted({t.process for t in traces})
    if len(processes) < 2 or not any(len(t.release_ns) for t in traces):
        return []
    end = max(int((t.release_ns + t.lateness_ns).max()) for t in traces if len(t.release_ns)) + BIN_NS
    bins = end // BIN_NS + 1
    held_by_all = np.ones(bins, dtype=bool)
    for proc in processes:
        held = np.zeros(bins + 1, dtype=np.int32)
        for t in traces:
            if t.process != proc:
                continue
            late = t.lateness_ns > threshold_ns
            lo = (t.release_ns[late] + BIN_NS - 1) // BIN_NS  # bins wholly inside [release, start]
            hi = (t.release_ns[late] + t.lateness_ns[late]) // BIN_NS
            ok = hi > lo
            np.add.at(held, lo[ok], 1)
            np.add.at(held, hi[ok], -1)
        held_by_all &= np.cumsum(held[:-1]) > 0
    edges = np.flatnonzero(np.diff(np.concatenate([[0], held_by_all.astype(np.int8), [0]])))
    return [(int(a) * BIN_NS, int(b) * BIN_NS) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _hit(release_ns: Ints, windows: list[tuple[int, int]], margin_ns: int) -> NDArray[np.bool_]:
    """Which releases fall in a window widened by ``margin_ns`` on both sides."""
    hit = np.zeros(len(release_ns), dtype=bool)
    for a, b in windows:
        hit |= (release_ns >= a - margin_ns) & (release_ns <= b + margin_ns)
    return hit


def hold_windows(release_ns: Ints, lateness_ns: Ints, threshold_ns: int) -> list[tuple[int, int]]:
    """The merged windows ``(release, start)`` in which one loop waited longer than ``threshold_ns`` to run."""
    late = lateness_ns > threshold_ns
    spans = sorted(zip(release_ns[late].tolist(), (release_ns + lateness_ns)[late].tolist(), strict=True))
    merged: list[tuple[int, int]] = []
    for a, b in spans:
        if merged and a <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], b))
        else:
            merged.append((a, b))
    return merged


def judge_outside(traces: list[Trace], windows: list[tuple[int, int]], planner: dict[str, Any] | None,
                  cycle_ns: int, compute_ns: int, time_scale: float) -> dict[str, Any]:
    """The loop targets judged on the JC and planner cycles outside ``windows`` (wall ns since the epoch), each
    widened by `MARGIN_NS` (or a JC's period, if longer): ``outside``, ``targets`` and the cycles excluded."""
    margin = int(MARGIN_NS * time_scale)
    jcs = [t for t in traces if t.name.startswith("JC_")]
    p99, ovr, excluded = [], [], 0
    for t in jcs:
        keep = ~_hit(t.release_ns, windows, max(margin, t.period_wall_ns))
        excluded += int((~keep).sum())
        lat = np.sort(t.lateness_ns[keep])
        p99.append(percentile(lat, 99) / 1e3)
        over = int(((t.lateness_ns + t.duration_ns)[keep] > t.period_wall_ns).sum())
        ovr.append(100.0 * over / max(int(keep.sum()), 1))
    missed, cycles, planner_excluded = None, 0, None
    if planner and "jobs" in planner and "job_cycles" in planner:
        starts = np.array(planner["job_cycles"], dtype=np.int64) * cycle_ns
        releases = np.round(np.concatenate([starts, starts + compute_ns]) * time_scale).astype(np.int64)
        n = len(starts)
        hit = _hit(releases, windows, margin)
        hit = hit[:n] | hit[n:]
        missed = sum(1 for job, h in zip(planner["jobs"], hit, strict=True)
                     if not h and missed_deadline(job, time_scale))
        cycles = n
        planner_excluded = int(hit.sum())
    outside = {"jc_lateness_p99_us": max(p99, default=None), "jc_overrun_pct": max(ovr, default=None),
               "planner_missed": missed}
    targets = loop_targets(
        {"loops": len(p99), "lateness_p99_us": outside["jc_lateness_p99_us"], "overrun_pct": outside["jc_overrun_pct"]},
        {"cycles": cycles, "missed": missed})
    return {"outside": outside, "targets": targets, "jc_cycles_excluded": excluded,
            "planner_cycles_excluded": planner_excluded}


def stall_report(traces: list[Trace], time_scale: float, planner: dict[str, Any] | None, cycle_ns: int,
                 compute_ns: int, threshold_ns: int = STALL_LATENESS_NS) -> dict[str, Any]:
    """``timing.stalls``: the stall windows of ``traces`` (`load_traces`) and the loop targets judged on the
    cycles outside them."""
    windows = find_stalls(traces, threshold_ns)
    lengths = [b - a for a, b in windows]
    judged = judge_outside(traces, windows, planner, cycle_ns, compute_ns, time_scale)
    out: dict[str, Any] = {
        "lateness_threshold_us": threshold_ns / 1e3, "processes": len({t.process for t in traces}),
        "count": len(windows), "total_ms": sum(lengths) / 1e6, "longest_ms": max(lengths, default=0) / 1e6,
        "windows": [[round(a / time_scale / 1e9, 4), (b - a) / 1e6] for a, b in windows[:LISTED]],
    }
    if judged["planner_cycles_excluded"] is not None:
        out["planner_cycles_excluded"] = judged["planner_cycles_excluded"]
    out["jc_cycles_excluded"] = judged["jc_cycles_excluded"]
    out["outside"] = judged["outside"]
    out["targets_outside_stalls"] = judged["targets"]
    return out


#: A loop's answer to a SYNC is looked for in its releases this long after the SYNC (or two periods, if longer).
ANSWER_WINDOW_NS = 10_000_000
#: An answer that started this close to the next SYNC, or later, counts as pushed past it.
ANSWER_SLACK_NS = 1_000_000


def unexplained_missing(cycles: list[tuple[float, float, set[str]]], traces: list[Trace], epoch_wall_ns: int,
                        senders: Callable[[str], Iterable[str]]) -> list[tuple[float, list[str]]]:
    """The cycles of a recording that lack a frame the host did not push out of them.

    ``cycles``: (start, end, frames missing) in CLOCK_REALTIME s, as `RecordingCheck.missing_cycles` gives them;
    ``senders(frame)``: the DBC nodes that send a frame. A missing frame is explained when one of its senders'
    answers to the cycle's SYNC (a release within `ANSWER_WINDOW_NS`, or two of its periods, after it) only
    started within `ANSWER_SLACK_NS` of the next SYNC or later: the host held that loop past the cycle's end, so
    its frame went into the next one. Returns (cycle start, frames) of the cycles left unexplained.
    """
    unexplained = []
    for start_s, end_s, missing in cycles:
        a, b = start_s * 1e9 - epoch_wall_ns, end_s * 1e9 - epoch_wall_ns
        names = {n for frame in missing for n in senders(frame)}
        held = False
        for t in traces:
            if t.name in names:
                answer = (t.release_ns >= a) & (t.release_ns <= a + max(2 * t.period_wall_ns, ANSWER_WINDOW_NS))
                held |= bool((t.release_ns[answer] + t.lateness_ns[answer] > b - ANSWER_SLACK_NS).any())
        if not held:
            unexplained.append((start_s, sorted(missing)))
    return unexplained
