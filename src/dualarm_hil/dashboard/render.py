"""The dashboard as rich renderables, formatted from a :class:`DashboardView` (no state of its own).

Angles are shown in degrees and rates in °/s (the wire carries rad and rad/s), positions in mm. A value from a
stale message is dimmed and its age is shown as ``STALE 3.2s``; a value never received is ``—``. The screen is
laid out for 120×40 and never needs more rows: a header line, the 12-joint table (16 lines), three panels side by
side (at most 21 lines), a status line, and one line for either the closing message or the rejections.

Rows are pre-formatted fixed-width ``Text`` lines rather than ``rich.table.Table`` cells: the same screen from
nested tables cost ~140 ms per refresh on the development machine, this ~10 ms (docs/dashboard.md).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from rich import box
from rich.console import Console, ConsoleOptions, Group, RenderResult
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from dualarm_hil.dashboard.model import DashboardView, JointView, Reading
from dualarm_hil.dashboard.source import FeedStatus

DEG = 180.0 / math.pi
NONE = "—"
STALE = "dim"
GOOD_STATES = {"OPERATIONAL"}
BAD_STATES = {"SAFE_HOLD", "FAULT"}
#: Widths of the arms, system and bus panels at 120 columns (what each needs for its widest value).
PANEL_WIDTHS = (38, 50, 32)
SCREEN_WIDTH = sum(PANEL_WIDTHS)
#: Timestamps above this (2001-09-09) are taken as Unix time, shown as a time of day.
EPOCH_LIKE_S = 1e9

#: A cell: its text and style.
Cell = tuple[str, str]


@dataclass(frozen=True, slots=True)
class LoopStatus:
    """The display loop's own figures: refresh rate, last and largest refresh time, frames in the last batch."""

    refresh_hz: float
    render_ms: float
    render_ms_max: float
    last_batch: int


def fit(text: str, width: int, right: bool = False) -> str:
    """``text`` padded to ``width`` cells, cut with an ellipsis when longer."""
    if len(text) > width:
        text = text[: max(width - 1, 0)] + "…"
    return text.rjust(width) if right else text.ljust(width)


def line(cells: Iterable[tuple[Cell, int, bool]], sep: str = " ") -> Text:
    """One fixed-width line from (cell, width, right-aligned) triples."""
    t = Text(no_wrap=True, overflow="crop")
    first = True
    for (text, style), width, right in cells:
        if not first:
            t.append(sep)
        first = False
        t.append(fit(text, width, right), style=style)
    return t


def short_age(age: float) -> str:
    """An age in at most 4 characters: 3.2s, 42s, 17m, 5h."""
    if age < 9.95:
        return f"{age:.1f}s"
    if age < 99.5:
        return f"{age:.0f}s"
    if age < 5970:
        return f"{age / 60:.0f}m"
    return f"{age / 3600:.0f}h"


def age_cell(reading: Reading | None) -> Cell:
    """A message's age: ``0.12s``, ``STALE 3.2s`` (bold yellow) when stale, ``—`` when never received."""
    if reading is None:
        return NONE, "dim"
    if reading.stale:
        return f"STALE {short_age(reading.age)}", "bold yellow"
    return f"{reading.age:.2f}s", ""


def value_cell(reading: Reading | None, signal: str, scale: float, fmt: str, style: str = "") -> Cell:
    """One signal of a reading, scaled and formatted; dimmed when the reading is stale."""
    if reading is None:
        return NONE, "dim"
    return format(float(reading[signal]) * scale, fmt), STALE if reading.stale else style


def triple_cell(reading: Reading | None, signals: Sequence[str], scale: float, fmt: str) -> Cell:
    """Three signals of a reading side by side (x y z, yaw pitch roll)."""
    if reading is None:
        return NONE, "dim"
    return " ".join(format(float(reading[s]) * scale, fmt) for s in signals), STALE if reading.stale else ""


def flag_cell(reading: Reading | None, signal: str) -> Cell:
    """A 1-bit signal as yes/no (yes in green)."""
    if reading is None:
        return NONE, "dim"
    on = bool(reading[signal])
    return ("yes" if on else "no"), STALE if reading.stale else ("bold green" if on else "")


def state_style(state: str | None) -> str:
    """Green when operational, red when held or faulted, yellow otherwise (booting)."""
    if state in GOOD_STATES:
        return "green"
    if state in BAD_STATES:
        return "bold red"
    return "yellow"


# -- the joint table ------------------------------------------------------------------------------------------
#: (header, width, right-aligned) of every column but faults, which takes the rest of the line.
JOINT_COLUMNS = (("joint", 5, False), ("mode", 5, False), ("desired", 9, True), ("actual", 9, True),
                 ("err", 7, True), ("desired", 8, True), ("actual", 8, True), ("N·m", 7, True),
                 ("state", 11, False), ("faults", 0, False), ("tlm age", 10, True))


def _joint_widths(width: int) -> list[int]:
    fixed = sum(w for _, w, _ in JOINT_COLUMNS) + len(JOINT_COLUMNS) - 1
    return [w if w else max(width - fixed, 8) for _, w, _ in JOINT_COLUMNS]


def joint_cells(j: JointView) -> list[Cell]:
    """The cells of one joint's row."""
    cmd, tlm = j.cmd, j.tlm
    cmd_stale = cmd is not None and cmd.stale
    tlm_stale = tlm is not None and tlm.stale
    # A stale command says so in the mode column (its desired values stay, dimmed): the planner fell silent.
    mode: Cell = (("STALE", "bold yellow") if cmd_stale else (j.mode, "")) if j.mode else (NONE, "dim")
    state: Cell = (j.state, STALE if tlm_stale else state_style(j.state)) if j.state else (NONE, "dim")
    if tlm is None:
        faults: Cell = (NONE, "dim")
    else:
        faults = (" ".join(j.faults), STALE if tlm_stale else "bold red")
    if j.error is None or tlm is None:
        err: Cell = (NONE, "dim")
    else:
        e = j.error * DEG
        err = (f"{e:+.3f}", STALE if tlm_stale else ("bold red" if abs(e) > 1.0 else ""))
    return [(j.spec.name, "bold"), mode,
            value_cell(cmd, "AngleSetpoint", DEG, "+.3f"), value_cell(tlm, "Angle", DEG, "+.3f"), err,
            value_cell(cmd, "RateSetpoint", DEG, "+.3f"), value_cell(tlm, "Rate", DEG, "+.3f"),
            value_cell(tlm, "Torque", 1.0, "+.2f"), state, faults, age_cell(tlm)]


def joints_block(view: DashboardView, width: int = SCREEN_WIDTH) -> Text:
    """The 12 joints grouped by arm: desired and actual angle and rate, tracking error, torque, state, faults, age."""
    widths = _joint_widths(width)
    rights = [r for _, _, r in JOINT_COLUMNS]
    # Group labels over the columns they span: angle (desired, actual), tracking error, rate, torque.
    groups = Text(no_wrap=True, overflow="crop")
    groups.append(" " * (widths[0] + widths[1] + 2))
    groups.append(fit("──── angle ° ─────", widths[2] + widths[3] + 1, True), style="bold")
    groups.append(" ")
    groups.append(fit("track", widths[4], True), style="bold")
    groups.append(" ")
    groups.append(fit("─── rate °/s ────", widths[5] + widths[6] + 1, True), style="bold")
    groups.append(" ")
    groups.append(fit("torque", widths[7], True), style="bold")
    head = line((((h, "bold"), w, r) for (h, _, r), w in zip(JOINT_COLUMNS, widths, strict=True)))
    rule = Text("─" * width, style="dim", no_wrap=True, overflow="crop")
    lines = [groups, head, rule]
    arm = None
    for j in view.joints:
        if arm is not None and j.spec.arm != arm:
            lines.append(rule)
        arm = j.spec.arm
        lines.append(line(zip(joint_cells(j), widths, rights, strict=True)))
    return Text("\n", no_wrap=True, overflow="crop").join(lines)


# -- panels ---------------------------------------------------------------------------------------------------
def _rows(rows: Iterable[Sequence[Cell]], widths: Sequence[int], rights: Sequence[bool]) -> Text:
    """Lines of cells in fixed columns; a row with fewer cells lets its last cell run to the end of the line."""
    out = []
    total = sum(widths) + len(widths) - 1
    for r in rows:
        n = len(r)
        ws = list(widths[:n])
        ws[-1] = total - sum(ws[:-1]) - (n - 1)
        out.append(line(zip(r, ws, rights[:n], strict=True)))
    return Text("\n", no_wrap=True, overflow="crop").join(out)


def arms_panel(view: DashboardView, width: int = PANEL_WIDTHS[0]) -> Panel:
    """Per arm: the handle relative to the end-effector (camera frames), the gripper's state, capture."""
    cat = view.catalog
    arms = view.arms
    inner = width - 4
    col = max((inner - 12) // max(len(arms), 1) - 1, 6)  # 12: the longest label; 10: "STALE 9.9s"
    widths = [inner - (col + 1) * len(arms), *([col] * len(arms))]
    rights = [False, *([True] * len(arms))]
    rows: list[list[Cell]] = [[("", ""), *((f"arm {a.arm}", "bold") for a in arms)]]
    for label, signal in (("handle x mm", "RelPosX"), ("handle y mm", "RelPosY"), ("handle z mm", "RelPosZ")):
        rows.append([(label, "bold"), *(value_cell(a.cam_pos, signal, 1e3, "+.1f") for a in arms)])
    for label, signal in (("yaw °", "RelYaw"), ("pitch °", "RelPitch"), ("roll °", "RelRoll")):
        rows.append([(label, "bold"), *(value_cell(a.cam_att, signal, DEG, "+.2f") for a in arms)])
    cam: list[Cell] = []
    for a in arms:
        r = a.cam_pos
        if r is None:
            cam.append((NONE, "dim"))
        elif not r["Valid"]:
            cam.append(("INVALID", STALE if r.stale else "bold red"))
        else:
            cam.append((f"#{int(r['Seq'])} {float(r['Age']) * 1e3:.0f}ms", STALE if r.stale else ""))
    rows.append([("cam seq/lag", "bold"), *cam])
    rows.append([("camera age", "bold"), *(age_cell(a.cam_pos) for a in arms)])
    grip: list[Cell] = []
    cmds: list[Cell] = []
    for a in arms:
        g, c = a.gripper, a.gripper_cmd
        if g is None:
            grip.append((NONE, "dim"))
        else:
            state = cat.choice(g.name, "State", g["State"])
            grip.append((f"{state} {float(g['Opening']) * 100:.0f}%",
                         STALE if g.stale else ("bold red" if state == "FAULT" else "")))
        cmds.append((NONE, "dim") if c is None else
                    (cat.choice(c.name, "Command", c["Command"]), STALE if c.stale else ""))
    rows.append([("gripper", "bold"), *grip])
    rows.append([("grip force N", "bold"), *(value_cell(a.gripper, "Force", 1.0, ".1f") for a in arms)])
    rows.append([("gripper cmd", "bold"), *cmds])
    rows.append([("capture box", "bold"), *(flag_cell(a.gripper, "InCaptureBox") for a in arms)])
    rows.append([("captured", "bold"), *(flag_cell(a.gripper, "Captured") for a in arms)])
    rows.append([("gripper age", "bold"), *(age_cell(a.gripper) for a in arms)])
    return Panel(_rows(rows, widths, rights), title="arms · handles · capture", box=box.ROUNDED, padding=(0, 1),
                 width=width)


#: FAULT_REPORT's Kind and Reaction in the words that fit the system panel
FAULT_KIND = {"LOST": "lost", "FROZEN": "frozen", "BABBLING": "babbling", "OUT_OF_LIMITS": "limits"}
FAULT_REACTION = {"STOP": "stop", "HOLD_ARM": "hold arm", "CONTINUE": "go on"}


def system_panel(view: DashboardView, width: int = PANEL_WIDTHS[1]) -> Panel:
    """Planner cycle and rate (SYNC), e-stop, base attitude and rate (GNC), reaction wheels, heartbeats."""
    cat = view.catalog
    inner = width - 4
    widths = (13, inner - 13 - 11 - 2, 11)
    rights = (False, False, True)
    rows: list[list[Cell]] = []

    def add(label: str, value: Cell, age: Cell | None = None) -> None:
        rows.append([(label, "bold"), value] if age is None else [(label, "bold"), value, age])

    sync = view.sync
    if sync is None:
        add("planner cycle", (NONE, "dim"), age_cell(None))
    else:
        rate = f"{view.planner_rate_hz:.2f} Hz" if view.planner_rate_hz is not None else "— Hz"
        add("planner cycle", (f"#{int(sync['CycleCounter'])}  {rate}", STALE if sync.stale else ""), age_cell(sync))
        add("planner time", (f"{float(sync['PlannerTime']):.2f} s", STALE if sync.stale else ""))
    add("SYNC lost", (str(view.sync_gaps), "bold red" if view.sync_gaps else ""))
    estop = view.estop
    if estop is None:
        add("e-stop", ("none seen", "dim"))
    else:
        active = bool(estop["Active"])
        reason = cat.choice("ESTOP", "Reason", estop["Reason"])
        add("e-stop", (f"{'STOP' if active else 'released'} ({reason})", "bold red" if active else ""),
            (f"{short_age(estop.age)} ago", ""))
    if not view.faults:
        add("faults found", ("none reported", "dim"))
    else:  # the newest FAULT_REPORT, numbered (its count says how many came before) and timed
        f = view.faults[-1]
        what = f"{f.node} {FAULT_KIND.get(f.kind, f.kind)}: {FAULT_REACTION.get(f.reaction, f.reaction)}"
        add("faults found", (what, "bold red" if f.reaction == "STOP" else "yellow"), (f"#{f.count} {f.t:.2f}s", ""))
    att, rate_r = view.reading("GNC_ATT"), view.reading("GNC_RATE")
    add("base y/p/r °", triple_cell(att, ("Yaw", "Pitch", "Roll"), DEG, "+.3f"), age_cell(att))
    add("base ω °/s", triple_cell(rate_r, ("RateX", "RateY", "RateZ"), DEG, "+.3f"), age_cell(rate_r))
    if (att is not None and not att["Valid"]) or (rate_r is not None and not rate_r["Valid"]):
        add("", ("GNC says INVALID", "bold red"))
    spd, cmd, trq = view.reading("RW_TLM_SPEED"), view.reading("RW_CMD"), view.reading("RW_TLM_TORQUE")
    add("wheels rad/s", triple_cell(spd, ("SpeedX", "SpeedY", "SpeedZ"), 1.0, "+.1f"), age_cell(spd))
    add("wheels cmd", triple_cell(cmd, ("SpeedSetpointX", "SpeedSetpointY", "SpeedSetpointZ"), 1.0, "+.1f"),
        age_cell(cmd) if cmd is not None else None)
    add("wheels N·m", triple_cell(trq, ("TorqueX", "TorqueY", "TorqueZ"), 1.0, "+.3f"))
    if spd is not None:
        state = cat.choice(spd.name, "State", spd["State"])
        faults = [s.removeprefix("Fault") for s in ("FaultE2E", "FaultWatchdog", "FaultSpeedLimit") if spd[s]]
        if trq is not None and trq["FaultTorqueSat"]:
            faults.append("TorqueSat")
        add("wheels state", (" ".join([state, *faults]), STALE if spd.stale else
                             ("bold red" if faults else state_style(state))))
    hbs = view.heartbeats
    missing = [h for h in hbs if h.missing]
    seen = sum(h.reading is not None for h in hbs)
    add("heartbeats", (f"{seen}/{len(hbs)} seen, {len(missing)} missing", "bold red" if missing else "green"))
    for h in missing[:4]:
        add("", (f"MISSING {h.node}", "bold red"), ("never" if h.reading is None else short_age(h.reading.age), ""))
    if len(missing) > 4:
        add("", (f"… and {len(missing) - 4} more missing", "bold red"))
    unwell = [h for h in hbs if not h.missing and h.reading is not None
              and (h.state != "OPERATIONAL" or h.reading["FaultActive"])]
    if unwell:
        names = ", ".join(f"{h.node} {h.state}{' fault' if h.reading and h.reading['FaultActive'] else ''}"
                          for h in unwell)
        add("", (names, "yellow"))
    return Panel(_rows(rows, widths, rights), title="planner · base · wheels · nodes", box=box.ROUNDED,
                 padding=(0, 1), width=width)


def bus_panel(view: DashboardView, width: int = PANEL_WIDTHS[2]) -> Panel:
    """Bus load (in the title), frames per second by message family, rejected frames (all reasons: status line),
    and, once any arrived, the error frames seen since the start and their rate."""
    bus = view.bus
    inner = width - 4
    widths = (inner - 4 - 6 - 2, 4, 6)
    rights = (False, True, True)
    rows: list[list[Cell]] = [[(f"frames, last {bus.window_s:g} s", "bold"), ("IDs", "bold"), ("fr/s", "bold")]]
    for fam, n_ids, rate in bus.families:
        style = "dim" if rate == 0 else ("bold red" if fam.startswith("(") else "")
        rows.append([(fam, style), (str(n_ids), style), (f"{rate:.0f}", style)])
    rows.append([("all", "bold"), (str(len(bus.by_id)), "bold"), (f"{bus.frames_per_s:.0f}", "bold")])
    total = sum(bus.rejections.values())
    if total:
        reasons = ", ".join(f"{k} {v}" for k, v in sorted(bus.rejections.items(), key=lambda kv: -kv[1]))
        rows.append([(f"rejected {total}: {reasons}", "bold red")])
    else:
        rows.append([("rejected 0", "green")])
    if bus.error_frames:
        rows.append([(f"error frames {bus.error_frames} · {bus.error_frames_per_s:.0f}/s", "bold red")])
    title = f"bus · load {bus.load * 100:.1f} % · {bus.bitrate / 1e6:g} Mbit/s"
    return Panel(_rows(rows, widths, rights), title=title, box=box.ROUNDED, padding=(0, 1), width=width)


def rejection_line(view: DashboardView) -> Text | None:
    """Every rejection reason with its count and the last rejected frame's detail (None when nothing rejected)."""
    rej = view.bus.rejections
    if not rej:
        return None
    t = Text(no_wrap=True, overflow="ellipsis")
    t.append("rejected by reason: " + " · ".join(f"{k} {v}" for k, v in sorted(rej.items(), key=lambda kv: -kv[1])),
             style="bold red")
    if view.bus.last_reject:
        t.append(f" · last: {view.bus.last_reject}", style="red")
    return t


# -- the screen -----------------------------------------------------------------------------------------------
def header(view: DashboardView, feed: FeedStatus | None) -> Text:
    """One line: what is listened to, the data time, how long it has been listened to."""
    src = feed.source if feed is not None else "frames"
    if feed is not None and feed.speed is not None:
        src += " (as fast as possible)" if feed.speed == 0 else f" ×{feed.speed:g}"
    t = Text(no_wrap=True, overflow="ellipsis")
    t.append("dualarm-hil dashboard", style="bold cyan")
    t.append(f"  ·  {src}")
    if view.now is None:
        t.append("  ·  waiting for frames…", style="yellow")
    else:
        span = view.now - view.first_t if view.first_t is not None else 0.0
        if view.now > EPOCH_LIKE_S:  # a live bus stamps frames with the wall clock: show the time of day
            clock = time.strftime("%H:%M:%S", time.localtime(view.now)) + f".{int(view.now % 1 * 10)}"
            t.append(f"  ·  {clock} ({span:.1f} s of data)")
        else:
            t.append(f"  ·  t = {view.now:.3f} s ({span:.1f} s of data)")
    return t


def status_line(view: DashboardView, feed: FeedStatus | None, loop: LoopStatus | None) -> Text:
    """Frames received vs absorbed and the queue; the display loop's refresh figures; an error if any."""
    t = Text(no_wrap=True, overflow="ellipsis")
    if feed is not None:
        queued = max(feed.received - view.absorbed, 0)
        t.append(f"received {feed.received} · absorbed {view.absorbed} · queued {queued} (max {feed.max_depth})")
    else:
        t.append(f"absorbed {view.absorbed}")
    if loop is not None:
        t.append(f" · refresh {loop.refresh_hz:g} Hz: {loop.last_batch} frames, "
                 f"{loop.render_ms:.0f} ms (max {loop.render_ms_max:.0f})")
    if feed is not None and feed.error:
        t.append(f" · ERROR {feed.error}", style="bold red")
    return t


@dataclass(frozen=True, slots=True)
class Screen:
    """The whole screen as one renderable, laid out for the width it is given."""

    view: DashboardView
    feed: FeedStatus | None = None
    loop: LoopStatus | None = None
    footer: str | None = None

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> RenderResult:
        width = options.max_width
        scale = min(width / SCREEN_WIDTH, 1.0)
        w_arms, w_sys, w_bus = (max(int(w * scale), 20) for w in PANEL_WIDTHS)
        w_sys += max(width - SCREEN_WIDTH, 0)  # a wider terminal gives the middle panel the room
        panels = Table.grid(padding=0)
        for w in (w_arms, w_sys, w_bus):
            panels.add_column(width=w, no_wrap=True)
        panels.add_row(arms_panel(self.view, w_arms), system_panel(self.view, w_sys), bus_panel(self.view, w_bus))
        parts = [header(self.view, self.feed), joints_block(self.view, width), panels,
                 status_line(self.view, self.feed, self.loop)]
        # One more line at most, so the screen never needs more than 40 rows: the closing line, else rejections.
        extra = Text(self.footer, style="bold") if self.footer else rejection_line(self.view)
        if extra is not None:
            parts.append(extra)
        yield Group(*parts)


def render(view: DashboardView, feed: FeedStatus | None = None, loop: LoopStatus | None = None,
           footer: str | None = None) -> Screen:
    """The whole screen: header, joints, the three panels side by side, status line, optional footer line."""
    return Screen(view, feed, loop, footer)
