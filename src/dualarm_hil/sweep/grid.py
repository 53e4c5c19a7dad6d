"""The grid of a sweep: which RunConfig fields can be swept, their values from text, and one point per run."""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass
from typing import Any

from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.fault_spec import parse_fault

#: Fields that are not swept with --param: the case and the seed have their own options, the rest is not a
#: single number or choice (the target velocities are swept one component at a time, `COMPONENTS`).
NOT_SWEPT = frozenset({"case", "seed", "target_velocity", "target_angular_velocity_deg", "node_jitter_us", "extra"})
#: One component of a three-number field, swept or set as a float of its own: ``target_velocity_y`` is the y
#: component of ``target_velocity`` (the other two keep their value).
COMPONENTS: dict[str, tuple[str, int]] = {f"{name}_{axis}": (name, i)
                                          for name in ("target_velocity", "target_angular_velocity_deg")
                                          for i, axis in enumerate("xyz")}
_TRUE, _FALSE = ("true", "yes", "on", "1"), ("false", "no", "off", "0")


class GridError(ValueError):
    """A parameter name or value the sweep cannot use (the message says which and what would do)."""


@dataclass(frozen=True)
class FieldKind:
    """How one RunConfig field's values are written: ``int``, ``float``, ``bool`` or one of ``choices``."""

    name: str
    kind: str
    choices: tuple[str, ...] = ()

    @property
    def numeric(self) -> bool:
        return self.kind in ("int", "float")

    def describe(self) -> str:
        return f"{self.name} ({'|'.join(self.choices)})" if self.choices else f"{self.name} ({self.kind})"


def _named_choices(hint: Any) -> Any:
    """The Literal of a union such as ``frames``' ``FrameSet | Frames``: a sweep's values are text, so it sweeps
    the named choices (a Frames object is given in Python only)."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        literals = [a for a in typing.get_args(hint) if typing.get_origin(a) is typing.Literal]
        if len(literals) == 1:
            return literals[0]
    return hint


def sweepable_fields() -> dict[str, FieldKind]:
    """Every RunConfig field with a numeric, boolean or choice value, by name."""
    hints = typing.get_type_hints(RunConfig)
    out = {}
    for f in dataclasses.fields(RunConfig):
        if f.name in NOT_SWEPT:
            continue
        hint = _named_choices(hints[f.name])
        if typing.get_origin(hint) is typing.Literal:
            out[f.name] = FieldKind(f.name, "choice", tuple(str(a) for a in typing.get_args(hint)))
        elif hint in (bool, int, float):
            out[f.name] = FieldKind(f.name, hint.__name__)
    out.update({name: FieldKind(name, "float") for name in COMPONENTS})
    return out


def config_kwargs(values: dict[str, Any]) -> dict[str, Any]:
    """RunConfig keyword arguments from field values, the `COMPONENTS` folded into their three-number fields
    (starting from the field's own value in ``values``, else RunConfig's default)."""
    out = {k: v for k, v in values.items() if k not in COMPONENTS}
    defaults = RunConfig()
    for name, value in values.items():
        if name in COMPONENTS:
            field, i = COMPONENTS[name]
            triple = list(out.get(field, getattr(defaults, field)))
            triple[i] = value
            out[field] = tuple(triple)
    return out


def field_kind(name: str) -> FieldKind:
    """The kind of the sweepable field ``name``; a GridError listing the valid names otherwise."""
    fields = sweepable_fields()
    if name not in fields:
        valid = ", ".join(k.describe() for k in fields.values())
        raise GridError(f"cannot sweep {name!r}: not a RunConfig field with a numeric or choice value; "
                        f"valid names: {valid}")
    return fields[name]


def _number(text: str) -> float:
    t = text.strip().lower()
    scale = {"k": 1e3, "m": 1e6}.get(t[-1:], 1.0)
    return float(t[:-1] if scale != 1.0 else t) * scale


def parse_value(kind: FieldKind, text: str) -> Any:
    """One value of the field from text (numbers may end in k or M: ``500k``)."""
    t = text.strip()
    try:
        if kind.kind == "bool":
            if t.lower() in _TRUE:
                return True
            if t.lower() in _FALSE:
                return False
            raise ValueError
        if kind.kind == "choice":
            if t not in kind.choices:
                raise ValueError
            return t
        x = _number(t)
        if not math.isfinite(x):
            raise ValueError
        if kind.kind == "int":
            if x != int(x):
                raise ValueError
            return int(x)
        return x
    except ValueError:
        expected = {"bool": "true or false", "int": "a whole number", "float": "a number",
                    "choice": " or ".join(kind.choices)}[kind.kind]
        raise GridError(f"{kind.name}: {text!r} is not {expected}") from None


def parse_values(name: str, text: str) -> list[Any]:
    """``a,b,c`` or the inclusive range ``START:STOP:STEP`` (numeric fields only) as the field's values."""
    kind = field_kind(name)
    t = text.strip()
    if not t:
        raise GridError(f"--values for {name} is empty")
    if ":" in t:
        parts = t.split(":")
        if not kind.numeric or len(parts) != 3:
            raise GridError(f"{name}: a range is START:STOP:STEP and needs a numeric field, got {text!r}")
        try:
            start, stop, step = (_number(p) for p in parts)
        except ValueError:
            raise GridError(f"{name}: range {text!r} has a part that is not a number") from None
        if step == 0 or (stop - start) * step < 0 or not all(map(math.isfinite, (start, stop, step))):
            raise GridError(f"{name}: range {text!r} never reaches STOP (STEP must be nonzero, towards STOP)")
        n = int(math.floor((stop - start) / step + 1e-9)) + 1
        if n > 10_000:
            raise GridError(f"{name}: range {text!r} has {n} values; at most 10000")
        values = [round(start + i * step, 12) for i in range(n)]
        return [parse_value(kind, repr(v)) for v in values]
    return [parse_value(kind, p) for p in t.split(",") if p.strip()]


def parse_assignment(text: str) -> tuple[str, Any]:
    """``NAME=VALUE`` for a fixed setting of every run of the sweep (``t_max_s=30``); ``fault=SPEC`` injects a
    fault (``NODE:KIND@ONSET_S[+DURATION_S]``, docs/faults.md) into every run, as ``faults``."""
    name, sep, value = text.partition("=")
    if not sep:
        raise GridError(f"--set expects NAME=VALUE, got {text!r}")
    name = name.strip().replace("-", "_")
    if name in ("fault", "faults"):
        try:
            return "faults", (parse_fault(value),)
        except ValueError as exc:
            raise GridError(str(exc)) from None
    return name, parse_value(field_kind(name), value)


def parse_assignments(texts: list[str]) -> dict[str, Any]:
    """Every ``--set``: a later one of a name wins, except ``fault=``, which add up."""
    fixed: dict[str, Any] = {}
    for text in texts:
        name, value = parse_assignment(text)
        fixed[name] = fixed.get("faults", ()) + value if name == "faults" else value
    return fixed


@dataclass(frozen=True)
class GridPoint:
    """One run of the sweep: its place in the grid, its config, or why the config is invalid."""

    index: int
    case: str
    param: str
    value: Any
    seed: int
    config: RunConfig | None
    error: str | None = None


def build_grid(cases: list[str], param: str, values: list[Any], seeds: list[int],
               fixed: dict[str, Any] | None = None) -> list[GridPoint]:
    """Every (case, value, seed) point; a value RunConfig refuses becomes a point with its error."""
    field_kind(param)
    fixed = dict(fixed or {})
    if param in fixed:
        raise GridError(f"{param} is both swept (--param) and fixed (--set)")
    points = []
    for case in cases:
        for value in values:
            for seed in seeds:
                try:
                    cfg: RunConfig | None = RunConfig(case=case, seed=seed,  # type: ignore[arg-type]
                                                      **config_kwargs({**fixed, param: value}))
                    error = None
                except (TypeError, ValueError) as exc:
                    cfg, error = None, f"invalid config: {exc}"
                points.append(GridPoint(len(points), case, param, value, seed, cfg, error))
    return points
