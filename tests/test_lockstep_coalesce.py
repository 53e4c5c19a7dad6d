"""Coalesced steps (``LockstepExecutor(coalesce=True)``): a coalescible component's idle instants run lazily, and
everything the other components see is what they see without it (issue #16)."""

from __future__ import annotations

import io

import can
from hypothesis import given, settings
from hypothesis import strategies as st

from dualarm_hil.bus.channel import IdealChannel
from dualarm_hil.component import Job
from dualarm_hil.executors.lockstep import LockstepExecutor, next_job_ns

MS = 1_000_000


class Integrator:
    """A coalescible stand-in for the plant: its state is a function of the time it was stepped to and of the
    input latched last; its latch publishes a snapshot (state, time) and takes the staged input."""

    coalescible = True

    def __init__(self, period_ns: int) -> None:
        self.name, self.period_ns, self.phase_ns = "integrator", period_ns, 0
        self.t_ns, self.x, self.u, self.staged = 0, 0, 1, 1
        self.snapshot = (0, 0)
        self.calls: list[int] = []

    def step(self, t_ns: int, rx: list[can.Message]) -> list[can.Message]:
        self.calls.append(t_ns)
        self.x += self.u * (t_ns - self.t_ns)  # constant input between latches: one step or many, the same
        self.t_ns = t_ns
        return []

    def latch(self) -> None:
        self.u = self.staged
        self.snapshot = (self.x, self.t_ns)


class Reader:
    """Reads the published snapshot, writes the input, sends a frame now and then; optionally declares jobs."""

    def __init__(self, name: str, period_ns: int, phase_ns: int, plant: Integrator, *, jobbed: bool,
                 send_every: int) -> None:
        self.name, self.period_ns, self.phase_ns = name, period_ns, phase_ns
        self.plant, self.send_every = plant, send_every
        self.seen: list[tuple[int, tuple[int, int], int]] = []
        self._jobs = (Job("work", period_ns * 3, phase_ns),) if jobbed else None
        self._n = 0

    def step(self, t_ns: int, rx: list[can.Message]) -> list[can.Message]:
        self.seen.append((t_ns, self.plant.snapshot, len(rx)))
        self._n += 1
        self.plant.staged = 1 + (t_ns // MS) % 3
        if self.send_every and self._n % self.send_every == 0:
            return [can.Message(arbitration_id=0x100 + len(self.name), data=b"\x01", is_extended_id=False)]
        return []


class LiveReader:
    """Reads the integrator's live state, stepped before it in an instant (priority -2, as the recorder is)."""

    def __init__(self, period_ns: int, plant: Integrator) -> None:
        self.name, self.period_ns, self.phase_ns = "live", period_ns, 0
        self.plant = plant
        self.seen: list[tuple[int, int, int]] = []

    def step(self, t_ns: int, rx: list[can.Message]) -> list[can.Message]:
        self.seen.append((t_ns, self.plant.x, self.plant.t_ns))
        return []


class JobbedReader(Reader):
    """A Reader stepped only where its job is due or frames wait."""

    def jobs(self) -> tuple[Job, ...]:
        return self._jobs or ()


def run(coalesce: bool, plant_ms: int, readers: list[tuple[int, int, bool, int]], t_end_ms: int,
        live_ms: int = 0):
    plant = Integrator(plant_ms * MS)
    log = io.StringIO()
    ex = LockstepExecutor(IdealChannel(latency_ns=MS // 3, log=log), coalesce=coalesce)
    ex.add(plant, can_node=False, priority=-1)
    rs: list = []
    if live_ms:
        rs.append(LiveReader(live_ms * MS, plant))
        ex.add(rs[0], can_node=False, priority=-2)
    for i, (period, phase, jobbed, send) in enumerate(readers):
        cls = JobbedReader if jobbed else Reader
        r = cls(f"r{i}", period * MS, phase * MS, plant, jobbed=jobbed, send_every=send)
        rs.append(r)
        ex.add(r)
    ex.add_latch(plant)
    stats = ex.run_until(t_end_ms * MS)
    ex.close()
    return [r.seen for r in rs], (plant.x, plant.t_ns, plant.snapshot), stats, log.getvalue(), plant.calls


@settings(max_examples=60, deadline=None)
@given(
    plant_ms=st.sampled_from([1, 2]),
    readers=st.lists(st.tuples(st.sampled_from([2, 4, 5, 6]), st.integers(0, 3), st.booleans(),
                               st.sampled_from([0, 1, 3])), min_size=1, max_size=4),
    t_end_ms=st.integers(1, 60),
    live=st.sampled_from([0, 3, 7]),
)
def test_coalesced_runs_equal_plain_runs(plant_ms, readers, t_end_ms, live) -> None:
    readers = [(p * plant_ms, ph * plant_ms, j, s) for p, ph, j, s in readers]  # the readers on the plant's grid
    plain = run(False, plant_ms, readers, t_end_ms, live * plant_ms)
    lazy = run(True, plant_ms, readers, t_end_ms, live * plant_ms)
    assert lazy[0] == plain[0]  # every reader saw the same snapshots (the live one: states) at the same instants
    assert lazy[1] == plain[1]  # the integrator ends in the same state
    assert lazy[2] == plain[2]  # the same RunStats (instants, steps, frames, idle)
    assert lazy[3] == plain[3]  # the same frame log
    assert len(lazy[4]) <= len(plain[4])


def test_idle_instants_of_the_plant_alone_run_as_one_step() -> None:
    seen, _, stats, _, calls = run(True, 1, [(5, 0, False, 0)], 20)
    assert calls == [0, 4 * MS, 5 * MS, 9 * MS, 10 * MS, 14 * MS, 15 * MS, 19 * MS, 20 * MS]
    assert stats.steps == 21 + 5 and stats.instants == 21
    assert [s[1][1] for s in seen[0]] == [0, 4 * MS, 9 * MS, 14 * MS, 19 * MS]  # the latch of the instant before


def test_next_job_ns_is_the_first_instant_at_or_after() -> None:
    jobs = (Job("a", 10 * MS), Job("b", 10 * MS, 4 * MS))
    assert [next_job_ns(jobs, t) for t in (0, 1, 4 * MS, 4 * MS + 1, 10 * MS, 11 * MS)] == [
        0, 4 * MS, 4 * MS, 10 * MS, 10 * MS, 14 * MS]
