"""A fault to inject, as the command line writes it: ``NODE:KIND@ONSET_S[+DURATION_S]`` (docs/faults.md).

The same spec drives a lockstep run (bus-model rules and wrapped components, `system.fault_injection`) and a
real-time run (signals to the node's process). Parsing checks the node against the DBC and every number for
being finite and in range, so a bad spec is one clear line before any work.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Literal

FaultKind = Literal["silent", "dead", "hang", "babble", "corrupt"]
KINDS: tuple[FaultKind, ...] = ("silent", "dead", "hang", "babble", "corrupt")
#: What each kind does (the help text and docs/faults.md say the same).
KIND_HELP = {
    "silent": "the node runs on but none of its frames reach the bus (its transmitter is dead)",
    "dead": "the node stops for good: no frames, and its drive is switched off (a JC's joint is then free)",
    "hang": "the node stops (no steps, no frames) with its outputs frozen: a JC's last torque stays applied",
    "babble": "the node floods the bus with its highest-priority frame, back to back",
    "corrupt": "each transmission of the node is destroyed with probability P (default 1): error frames, "
               "retransmissions and, at TEC > 255, bus-off",
}
#: The longest onset or duration a spec may give [s] (a day: anything longer is a typo, and ns stay exact).
MAX_TIME_S = 86_400.0
_SPEC = re.compile(r"^(?P<node>[A-Za-z0-9_]+):(?P<kind>[a-z]+)(?:=(?P<p>[^@]+))?@(?P<onset>[^+]+)"
                   r"(?:\+(?P<dur>.+))?$")


@dataclass(frozen=True)
class FaultSpec:
    """One injected fault: ``node`` goes ``kind`` at ``onset_ns`` for ``duration_ns`` (None: to the end)."""

    node: str
    kind: FaultKind
    onset_ns: int
    duration_ns: int | None = None
    #: corrupt's probability per transmission attempt (1 for the other kinds)
    probability: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"fault kind must be one of {', '.join(KINDS)}; got {self.kind!r}")
        if type(self.onset_ns) is not int or self.onset_ns < 0:
            raise ValueError(f"fault onset must be a whole number of ns >= 0, got {self.onset_ns!r}")
        if self.duration_ns is not None and (type(self.duration_ns) is not int or self.duration_ns <= 0):
            raise ValueError(f"fault duration must be a whole number of ns > 0, got {self.duration_ns!r}")
        if not (isinstance(self.probability, int | float) and 0.0 < self.probability <= 1.0):
            raise ValueError(f"fault probability must be in (0, 1], got {self.probability!r}")
        if self.kind != "corrupt" and self.probability != 1.0:
            raise ValueError(f"only corrupt takes a probability (corrupt=P), not {self.kind}")
        if self.kind == "dead" and self.duration_ns is not None:
            raise ValueError("a dead node does not come back: give dead no +DURATION (hang stops a node for a while)")

    @property
    def stop_ns(self) -> int | None:
        """When the fault ends (None: it lasts to the end of the run)."""
        return None if self.duration_ns is None else self.onset_ns + self.duration_ns

    def active(self, t_ns: int) -> bool:
        """Whether the fault is on at ``t_ns``."""
        return t_ns >= self.onset_ns and (self.stop_ns is None or t_ns < self.stop_ns)

    def __str__(self) -> str:
        kind = f"corrupt={self.probability:g}" if self.kind == "corrupt" and self.probability != 1.0 else self.kind
        text = f"{self.node}:{kind}@{self.onset_ns / 1e9:g}"
        return text if self.duration_ns is None else f"{text}+{self.duration_ns / 1e9:g}"

    def as_dict(self) -> dict[str, object]:
        """Plain data for summary.json (``faults.injected``)."""
        return {"spec": str(self), "node": self.node, "kind": self.kind, "onset_s": self.onset_ns / 1e9,
                "duration_s": None if self.duration_ns is None else self.duration_ns / 1e9,
                "probability": self.probability}


def _seconds(text: str, what: str, spec: str, *, positive: bool) -> int:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"fault {spec!r}: {what} {text!r} is not a number of seconds") from None
    low_ok = value > 0 if positive else value >= 0
    if not (math.isfinite(value) and low_ok and value <= MAX_TIME_S):
        bound = "> 0" if positive else ">= 0"
        raise ValueError(f"fault {spec!r}: {what} must be {bound} and at most {MAX_TIME_S:g} s, got {text}")
    return int(round(value * 1e9))


def parse_fault(spec: str, nodes: tuple[str, ...] | list[str] | None = None) -> FaultSpec:
    """``NODE:KIND@ONSET_S[+DURATION_S]`` (KIND ``corrupt=P`` with a probability) as a `FaultSpec`.

    ``nodes`` are the names allowed (default: the DBC's nodes). Raises ValueError naming what is wrong.
    """
    m = _SPEC.match(spec.strip())
    if m is None:
        raise ValueError(f"fault {spec!r} is not NODE:KIND@ONSET_S[+DURATION_S] (e.g. JC_A3:silent@10, "
                         "CAM_A:babble@10+5, GNC:corrupt=0.5@12)")
    if nodes is None:
        from dualarm_hil.bus import load_database

        nodes = [n.name for n in load_database().nodes]
    node, kind = m.group("node").upper(), m.group("kind")
    if node not in nodes:
        raise ValueError(f"fault {spec!r}: unknown node {m.group('node')!r}; nodes are {', '.join(nodes)}")
    if kind not in KINDS:
        raise ValueError(f"fault {spec!r}: unknown kind {kind!r}; kinds are {', '.join(KINDS)}")
    probability = 1.0
    if m.group("p") is not None:
        if kind != "corrupt":
            raise ValueError(f"fault {spec!r}: only corrupt takes a probability (corrupt=P)")
        try:
            probability = float(m.group("p"))
        except ValueError:
            raise ValueError(f"fault {spec!r}: probability {m.group('p')!r} is not a number") from None
        if not (math.isfinite(probability) and 0.0 < probability <= 1.0):
            raise ValueError(f"fault {spec!r}: corrupt's probability must be in (0, 1], got {m.group('p')}")
    onset = _seconds(m.group("onset"), "onset", spec, positive=False)
    duration = None if m.group("dur") is None else _seconds(m.group("dur"), "duration", spec, positive=True)
    try:
        return FaultSpec(node, kind, onset, duration, probability)  # type: ignore[arg-type]
    except ValueError as exc:
        raise ValueError(f"fault {spec!r}: {exc}") from None
