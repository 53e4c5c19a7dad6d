"""A fault campaign: one capture run per case × node × kind × onset × seed, on the sweep's backends (a local
process pool or Dask), written to faults.csv as runs finish, then campaign.json, a matrix plot and a table
(docs/faults.md). An interrupted campaign keeps every row that finished.
"""

from __future__ import annotations

import json
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dualarm_hil.sweep.backends import Result, run_points
from dualarm_hil.sweep.grid import GridPoint
from dualarm_hil.sweep.results import CsvRows, write_json
from dualarm_hil.sweep.rows import run_point
from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.fault_spec import KINDS

#: The columns of faults.csv, in order (docs/faults.md).
COLUMNS: tuple[str, ...] = ("index", "case", "node", "kind", "onset_s", "seed", "outcome", "detected_as",
                            "detection_latency_s", "capture_time_s", "unsafe", "max_limit_violation_rad",
                            "max_live_joint_rate_after_reaction_rad_s", "sim_time_s", "wall_time_s", "error")
#: The outcomes of a cell, best first: a cell of several runs shows its worst.
OUTCOME_ORDER = ("captured", "captured_degraded", "fault_stop", "no_capture", "undetected", "unsafe", "failed",
                 "invalid", "interrupted")


@dataclass(frozen=True)
class CampaignSpec:
    """What a campaign runs: every node × kind × onset × seed of each case, each with the ``fixed`` settings."""

    cases: tuple[str, ...]
    nodes: tuple[str, ...]
    kinds: tuple[str, ...] = KINDS
    onsets_s: tuple[float, ...] = (5.0, 10.0, 15.0)
    seeds: tuple[int, ...] = (0,)
    fixed: dict[str, Any] = field(default_factory=dict)
    workers: int | None = None
    scheduler: str | None = None
    plots: bool = True

    def as_dict(self) -> dict[str, Any]:
        return {"cases": list(self.cases), "nodes": list(self.nodes), "kinds": list(self.kinds),
                "onsets_s": list(self.onsets_s), "seeds": list(self.seeds), "fixed": dict(self.fixed),
                "workers": self.workers, "scheduler": self.scheduler}


def fault_text(node: str, kind: str, onset_s: float) -> str:
    """The ``--fault`` spec of one campaign run (babble lasts 5 s; the other kinds to the end of the run)."""
    return f"{node}:{kind}@{onset_s:g}" + ("+5" if kind == "babble" else "")


def campaign_points(spec: CampaignSpec) -> list[GridPoint]:
    """Every run of the campaign; a combination RunConfig refuses becomes a point with its error."""
    points = []
    for case in spec.cases:
        for node in spec.nodes:
            for kind in spec.kinds:
                for onset in spec.onsets_s:
                    text = fault_text(node, kind, onset)
                    for seed in spec.seeds:
                        try:
                            cfg: RunConfig | None = RunConfig(case=case, seed=seed, faults=(text,), **spec.fixed)
                            error = None
                        except (TypeError, ValueError) as exc:
                            cfg, error = None, f"invalid config: {exc}"
                        points.append(GridPoint(len(points), case, "fault", text, seed, cfg, error))
    return points


def campaign_row(point: GridPoint, sweep_row: dict[str, Any], summary: dict[str, Any] | None) -> dict[str, Any]:
    """The faults.csv row of one run, from its summary (or the sweep row's error when it has none)."""
    node, rest = str(point.value).split(":", 1)
    kind, onset = rest.split("@", 1)
    row: dict[str, Any] = dict.fromkeys(COLUMNS)
    row.update(index=point.index, case=point.case, node=node, kind=kind.split("=")[0],
               onset_s=float(onset.split("+")[0]), seed=point.seed, wall_time_s=sweep_row.get("wall_time_s"),
               error=sweep_row.get("error"))
    if summary is None:
        row["outcome"] = sweep_row.get("status") or "failed"
        return row
    injected = summary["faults"]["injected"][0]
    mine = [d for d in summary["faults"]["detected"] if d["node"] == node]
    safety = summary["safety"]
    row.update(outcome=summary["outcome"], detected_as="+".join(sorted({d["kind"] for d in mine})) or None,
               detection_latency_s=injected["latency_s"],
               capture_time_s=max(summary["capture_time_by_arm_s"].values(), default=None),
               unsafe=safety["unsafe"], max_limit_violation_rad=safety["max_limit_violation_rad"],
               max_live_joint_rate_after_reaction_rad_s=safety["max_live_joint_rate_after_reaction_rad_s"],
               sim_time_s=summary["sim_time_s"])
    return row


def worst(outcomes: Sequence[str]) -> str:
    """The worst of a cell's outcomes (`OUTCOME_ORDER`)."""
    rank = {o: i for i, o in enumerate(OUTCOME_ORDER)}
    return max(outcomes, key=lambda o: rank.get(o, len(rank)))


def matrix(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, dict[str, Counter]]]:
    """case -> node -> kind -> the outcomes' counts over onsets and seeds."""
    out: dict[str, dict[str, dict[str, Counter]]] = {}
    for r in rows:
        out.setdefault(r["case"], {}).setdefault(r["node"], {}).setdefault(r["kind"], Counter())[r["outcome"]] += 1
    return out


@dataclass
class CampaignOutcome:
    """Every row (completion order), whether it was interrupted, the files written."""

    points: list[GridPoint]
    rows: list[dict[str, Any]]
    interrupted: bool
    wall_time_s: float
    files: list[Path]


def run_campaign(spec: CampaignSpec, out: Path, *, on_start: Callable[[int], None] | None = None,
                 on_row: Callable[[dict[str, Any]], None] | None = None,
                 command: list[str] | None = None) -> CampaignOutcome:
    """Run ``spec`` into ``out``: faults.csv (row by row), runs/*.json, campaign.json, matrix.md and
    fault_matrix.png."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    points = campaign_points(spec)
    meta: dict[str, Any] = {"spec": spec.as_dict(), "command": command, "runs": len(points),
                            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "completed": 0, "interrupted": None}
    write_json(out / "campaign.json", meta)
    if on_start is not None:
        on_start(len(points))
    by_index = {p.index: p for p in points}
    rows: list[dict[str, Any]] = []
    interrupted = False
    t0 = time.perf_counter()
    with CsvRows(out / "faults.csv", COLUMNS) as csv_rows:

        def take(result: Result) -> None:
            sweep_row, summary = result
            point = by_index[sweep_row["index"]]
            row = campaign_row(point, sweep_row, summary)
            csv_rows.write(row)
            rows.append(row)
            if summary is not None:
                name = f"{point.index:04d}-{point.case}-{str(point.value).replace(':', '_')}-seed{point.seed}.json"
                (out / "runs" / name).write_text(json.dumps(summary, indent=2) + "\n")
            if on_row is not None:
                on_row(row)

        for p in points:
            if p.config is None:
                take(run_point(p))
        results = run_points([p for p in points if p.config is not None], spec.workers, spec.scheduler)
        try:
            for result in results:
                take(result)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            close = getattr(results, "close", None)
            if close is not None:
                close()
    wall = time.perf_counter() - t0
    files = [out / "faults.csv", out / "campaign.json"]
    if rows:
        (out / "matrix.md").write_text(markdown(rows, spec))
        files.append(out / "matrix.md")
    if spec.plots and rows:
        files.append(write_matrix_plot(out / "fault_matrix.png", rows, spec))
    cells = {case: {node: {kind: {"worst": worst(list(c)), "counts": dict(c)} for kind, c in kinds.items()}
                    for node, kinds in nodes.items()} for case, nodes in matrix(rows).items()}
    meta.update(completed=len(rows), interrupted=interrupted, wall_time_s=wall,
                finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"), matrix=cells)
    write_json(out / "campaign.json", meta)
    return CampaignOutcome(points, sorted(rows, key=lambda r: r["index"]), interrupted, wall, files)


#: One letter per outcome, for the counts in a matrix cell ("2F 1C": two fault_stop, one captured).
LETTERS = {"captured": "C", "captured_degraded": "D", "fault_stop": "F", "unsafe": "U", "undetected": "N",
           "no_capture": "X", "failed": "E", "invalid": "I", "interrupted": "S"}
#: Cell colours of the matrix plot, by outcome.
COLOURS = {"captured": "#2e7d32", "captured_degraded": "#9ccc65", "fault_stop": "#42a5f5", "no_capture": "#bdbdbd",
           "undetected": "#ffb300", "unsafe": "#e53935", "failed": "#6a1b9a", "invalid": "#000000",
           "interrupted": "#ffffff"}


def write_matrix_plot(path: Path, rows: Sequence[dict[str, Any]], spec: CampaignSpec) -> Path:
    """node × kind per case, each cell coloured by its worst outcome and labelled with the outcomes' counts."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    cells = matrix(rows)
    cases = [c for c in spec.cases if c in cells]
    fig, axes = plt.subplots(1, len(cases), figsize=(2.2 + 1.6 * len(spec.kinds) * len(cases),
                                                     1.2 + 0.38 * len(spec.nodes)), squeeze=False)
    for ax, case in zip(axes[0], cases, strict=True):
        for i, node in enumerate(spec.nodes):
            for j, kind in enumerate(spec.kinds):
                counts = cells[case].get(node, {}).get(kind)
                if not counts:
                    continue
                w = worst(list(counts))
                ax.add_patch(plt.Rectangle((j, i), 1, 1, facecolor=COLOURS.get(w, "#000000"), edgecolor="white",
                                           linewidth=1.0))
                label = " ".join(f"{n}{LETTERS.get(o, '?')}" for o, n in sorted(counts.items()))
                ax.text(j + 0.5, i + 0.5, label, ha="center", va="center", fontsize=6)
        ax.set_xlim(0, len(spec.kinds))
        ax.set_ylim(len(spec.nodes), 0)
        ax.set_xticks([j + 0.5 for j in range(len(spec.kinds))], spec.kinds, fontsize=8)
        ax.set_yticks([i + 0.5 for i in range(len(spec.nodes))], spec.nodes, fontsize=7)
        ax.set_title(f"case {case}", fontsize=9)
    shown = sorted({r["outcome"] for r in rows}, key=lambda o: OUTCOME_ORDER.index(o) if o in OUTCOME_ORDER else 99)
    fig.legend(handles=[Patch(color=COLOURS.get(o, "#000000"), label=f"{o} ({LETTERS.get(o, '?')})")
                        for o in shown], loc="lower center",
               ncol=len(shown), fontsize=7, frameon=False)
    fig.suptitle(f"fault campaign: worst outcome per cell over onsets {', '.join(f'{t:g}' for t in spec.onsets_s)} s",
                 fontsize=9)
    fig.tight_layout(rect=(0, 0.05, 1, 0.95))
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def markdown(rows: Sequence[dict[str, Any]], spec: CampaignSpec) -> str:
    """The matrix as Markdown tables, one per case: each cell the worst outcome and the counts (`LETTERS`)."""
    cells = matrix(rows)
    out = []
    for case in spec.cases:
        if case not in cells:
            continue
        out += [f"case {case}:", "", "| node | " + " | ".join(spec.kinds) + " |",
                "|---|" + "---|" * len(spec.kinds)]
        for node in spec.nodes:
            entries = []
            for kind in spec.kinds:
                counts = cells[case].get(node, {}).get(kind)
                entries.append("—" if not counts else f"{worst(list(counts))} "
                               + " ".join(f"{n}{LETTERS.get(o, '?')}" for o, n in sorted(counts.items())))
            out.append(f"| {node} | " + " | ".join(entries) + " |")
        out.append("")
    return "\n".join(out)


def table(rows: Sequence[dict[str, Any]], spec: CampaignSpec):
    """The matrix as rich tables (one per case): the worst outcome per node × kind, and the counts."""
    from rich.table import Table

    cells = matrix(rows)
    style = {"captured": "green", "captured_degraded": "green", "fault_stop": "cyan", "no_capture": "white",
             "undetected": "yellow", "unsafe": "bold red", "failed": "magenta"}
    tables = []
    for case in spec.cases:
        if case not in cells:
            continue
        t = Table(title=f"fault campaign — case {case} (worst outcome over onsets and seeds; n = runs)")
        t.add_column("node")
        for kind in spec.kinds:
            t.add_column(kind)
        for node in spec.nodes:
            entries = []
            for kind in spec.kinds:
                counts = cells[case].get(node, {}).get(kind)
                if not counts:
                    entries.append("—")
                    continue
                w = worst(list(counts))
                entries.append(f"[{style.get(w, 'white')}]{w}[/] ({sum(counts.values())})")
            t.add_row(node, *entries)
        tables.append(t)
    return tables
