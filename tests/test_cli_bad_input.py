"""Bad input gets one clear line (issue #13 item 8): every numeric option refuses NaN, infinities and values out
of its range with one stderr line naming the option, exit 2, before any work; so do a bad ``--out``, a
``--dbc`` that is not a DBC and a ``--replay`` log that cannot be replayed (one that breaks off: exit 1)."""

from __future__ import annotations

import argparse
import contextlib
import io
import math
from pathlib import Path

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dualarm_hil.cli import build_parser, main
from dualarm_hil.cli.arguments import integer, number, output_dir
from dualarm_hil.dashboard.app import Dashboard
from dualarm_hil.dashboard.synthetic import SyntheticTraffic

#: The real loop, for the tests that replay (the autouse fixture replaces it with a stand-in that fails).
DASHBOARD_RUN = Dashboard.run
BAD_FLOATS = ["nan", "inf", "1e400", "-1e400", "", "abc"]


class WorkStartedError(AssertionError):
    """A command went on to do work with an input it should have refused."""


@pytest.fixture(autouse=True)
def no_work(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every entry point of real work fails the test: a refused input must end before any of them."""
    import dualarm_hil.dashboard.app as app
    import dualarm_hil.realtime.launcher as launcher
    import dualarm_hil.realtime.node_main as node_main
    import dualarm_hil.sweep.engine as engine
    import dualarm_hil.system.lockstep_run as lockstep_run
    import dualarm_hil.system.schedule_sim as schedule_sim

    def work(*_a: object, **_k: object) -> None:
        raise WorkStartedError("the command started work")

    for module, name in ((lockstep_run, "run_capture"), (launcher, "run_realtime"), (engine, "run_sweep"),
                         (schedule_sim, "simulate_schedule")):
        monkeypatch.setattr(module, name, work)
    monkeypatch.setattr(node_main.NodeProcess, "run", work)
    monkeypatch.setattr(app.Dashboard, "run", work)


def call(argv: list[str]) -> tuple[int, str]:
    """``main(argv)``'s exit status (returned or raised by argparse) and its stderr."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code  # type: ignore[assignment]
    return int(code or 0), err.getvalue()


def assert_one_line(err: str, *words: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and all(w in lines[0] for w in words), err


# (subcommand and fixed options, option, bad values): each value alone must be refused naming the option.
NUMERIC = [
    (["run"], "--t-max", [*BAD_FLOATS, "0", "-1", "1e300"]),
    (["run"], "--cycle-hz", [*BAD_FLOATS, "0", "1e300"]),
    (["run"], "--compute-ms", [*BAD_FLOATS, "-1", "1e300"]),
    (["run"], "--camera-latency-ms", [*BAD_FLOATS, "-1", "1e300"]),
    (["run"], "--gnc-latency-ms", [*BAD_FLOATS, "1e300"]),
    (["run"], "--k-position", [*BAD_FLOATS, "0", "1e300"]),
    (["run"], "--k-orientation", [*BAD_FLOATS, "0"]),
    (["run"], "--loss", [*BAD_FLOATS, "-0.1", "1.5"]),
    (["run"], "--heartbeat-misses", ["", "abc", "1.5", "0", "41"]),
    (["run"], "--channel-latency-us", [*BAD_FLOATS, "-1", "1e300"]),
    (["run"], "--jitter-us", [*BAD_FLOATS, "-1", "1e300", "CAM_A=nan", "CAM_A=inf", "=5"]),
    (["run"], "--jc-drift-ppm", [*BAD_FLOATS, "1e5", "-1e300"]),
    (["run"], "--jc-drift-spread-ppm", [*BAD_FLOATS, "-1"]),
    (["run"], "--jc-watchdog-periods", [*BAD_FLOATS, "0", "1e300"]),
    (["run"], "--pace", [*BAD_FLOATS, "0", "-1", "1e300"]),
    (["run"], "--bitrate", [*BAD_FLOATS, "infM", "nank", "1e30", "0", "100k"]),
    (["run"], "--seed", ["-1", "1" + "0" * 30, "1.5", "", "nan"]),
    (["run"], "--counter-tolerance", ["0", "15", "1" + "0" * 30, "nan"]),
    (["run"], "--target-velocity", ["nan,0,0", "0,inf,0", "1e400,0,0", "1e300,0,0", "1,2", ""]),
    (["run"], "--target-omega", ["nan,0,0", "0,0,1e300"]),
    (["run", "--realtime"], "--time-scale", [*BAD_FLOATS, "0.5", "1e300"]),
    (["run", "--realtime"], "--rt-priority", ["0", "-5", "97", "1e30", "nan", ""]),
    (["sweep", "--param", "loss", "--values", "0"], "--t-max", [*BAD_FLOATS, "0", "1e300"]),
    (["sweep", "--param", "loss", "--values", "0"], "--seeds", ["0", "1" + "0" * 30, "nan"]),
    (["sweep", "--param", "loss", "--values", "0"], "--first-seed", ["-1", "1" + "0" * 30]),
    (["sweep", "--param", "loss", "--values", "0"], "--workers", ["0", "1" + "0" * 30]),
    (["bus-load"], "--cycle-hz", [*BAD_FLOATS, "0", "1e300"]),
    (["bus-load"], "--jitter-us", [*BAD_FLOATS, "-1", "1e300"]),
    (["bus-load"], "--sync-tick-us", [*BAD_FLOATS, "0", "1e300"]),
    (["bus-load"], "--simulate", [*BAD_FLOATS, "-1", "1e300"]),
    (["bus-load"], "--bitrate", ["0", "1" + "0" * 30, "nan"]),
    (["bus-load"], "--seed", ["-1", "1" + "0" * 30]),
    (["dashboard", "--replay", "x.log"], "--speed", [*BAD_FLOATS, "-2", "1e300"]),
    (["dashboard", "--replay", "x.log"], "--refresh-hz", [*BAD_FLOATS, "0", "1e300"]),
    (["dashboard", "--replay", "x.log"], "--stale-factor", [*BAD_FLOATS, "0", "1e300"]),
    (["dashboard", "--replay", "x.log"], "--bitrate", ["0", "1" + "0" * 30]),
    (["node", "plant"], "--time-scale", [*BAD_FLOATS, "0"]),
    (["node", "plant"], "--duration", [*BAD_FLOATS, "0"]),
    (["node", "plant"], "--shm-timeout", [*BAD_FLOATS, "0"]),
    (["node", "plant"], "--prepoll-us", [*BAD_FLOATS, "1e300"]),
    (["node", "plant"], "--jc-offset-us", [*BAD_FLOATS]),
    (["node", "plant"], "--rt-priority", ["0", "100", "1" + "0" * 30]),
    (["node", "plant"], "--epoch-ns", ["-1", "1" + "0" * 30]),
]
CASES = [pytest.param(head, option, value, id=f"{head[0]} {option} {value!r}")
         for head, option, values in NUMERIC for value in values]


@pytest.mark.parametrize(("head", "option", "value"), CASES)
def test_a_bad_number_is_one_line_naming_the_option_exit_2_before_any_work(head: list[str], option: str,
                                                                          value: str, tmp_path: Path) -> None:
    out = tmp_path / "out"
    extra = ["--out", str(out)] if head[0] in ("run", "sweep") else []
    code, err = call([*head, *extra, f"{option}={value}"])  # '=': values that begin with '-' too
    assert code == 2
    assert_one_line(err, f"dualarm-hil {head[0]}: error: argument ", option, repr(value))
    assert not out.exists()


def test_a_negative_value_given_apart_gets_a_hint_to_use_equals(tmp_path: Path) -> None:
    code, err = call(["run", "--out", str(tmp_path / "o"), "--t-max", "-inf"])
    assert code == 2
    assert_one_line(err, "argument --t-max", "--t-max=VALUE")


def test_the_ranges_are_refused_not_only_nan_values_at_the_edges_pass(tmp_path: Path) -> None:
    """The edges of the ranges are valid input: they reach the work (here: the stand-in that fails)."""
    for argv in (["--loss", "1", "--counter-tolerance", "14", "--cycle-hz", "1000", "--compute-ms", "0"],
                 ["--t-max", "86400", "--bitrate", "125k", "--jitter-us", "CAM_A=1e6", "--seed", str(2**32 - 1)]):
        with pytest.raises(WorkStartedError):
            main(["run", "--no-plots", "--out", str(tmp_path / "o"), *argv])


# --- --out -------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("command", [["run"], ["sweep", "--param", "loss", "--values", "0"]])
@pytest.mark.parametrize(("make", "words"), [
    (lambda d: str(d / "file"), ["is a file, not a folder"]),
    (lambda d: str(d / "file" / "run"), ["is under the file"]),
    (lambda d: "", ["must name a folder"]),
    (lambda d: " ", ["must name a folder"]),
])
def test_an_out_that_is_a_file_under_a_file_or_empty_is_refused(command, make, words, tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    before = sorted(tmp_path.iterdir())
    code, err = call([*command, "--out", make(tmp_path)])
    assert code == 2
    assert_one_line(err, "argument --out", *words)
    assert sorted(tmp_path.iterdir()) == before


def test_an_out_where_nothing_may_be_written_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """We run as root here, whom chmod does not stop: os.access stands in for an unwritable folder."""
    import dualarm_hil.cli.arguments as arguments

    monkeypatch.setattr(arguments.os, "access", lambda path, mode: Path(path) != tmp_path)
    code, err = call(["run", "--out", str(tmp_path / "new")])
    assert code == 2
    assert_one_line(err, "argument --out", "cannot write in")
    assert not (tmp_path / "new").exists()


def test_an_out_the_parser_passes_but_the_system_refuses_is_one_line() -> None:
    """/proc passes os.access for root, yet no folder can be made in it: the run ends before any work."""
    if not Path("/proc/self").exists():
        pytest.skip("no /proc")
    code, err = call(["run", "--no-plots", "--out", "/proc/no-such-dir/run"])
    assert code == 2
    assert_one_line(err, "--out '/proc/no-such-dir/run': cannot make the folder")


# --- --dbc ---------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("command", [["bus-load", "--simulate", "0"], ["dashboard", "--replay", "{log}"]])
@pytest.mark.parametrize(("content", "words"), [
    (b"hello, this is not a DBC\n", ["is not a DBC file: invalid syntax at line 1, column 1"]),
    (b"", ["is not a DBC file: invalid syntax at line 1"]),
    (bytes(range(256)) * 4, ["is not a DBC file"]),
])
def test_a_dbc_that_is_not_a_dbc_names_the_parse_error_in_one_line(command, content, words, tmp_path: Path) -> None:
    dbc = tmp_path / "bad.dbc"
    dbc.write_bytes(content)
    code, err = call([a.format(log=write_logs(tmp_path)["log"]) for a in command] + ["--dbc", str(dbc)])
    assert code == 2
    assert_one_line(err, "--dbc", *words)


# --- dashboard --replay -------------------------------------------------------------------------------------------

def write_logs(folder: Path) -> dict[str, Path]:
    """One good log of each format: 1 s of synthetic cycles."""
    traffic = SyntheticTraffic()
    frames = sorted((m for k in range(4) for m in traffic.cycle(k, k * 0.25)), key=lambda m: m.timestamp)
    paths = {ext: folder / f"good.{ext}" for ext in ("log", "asc", "blf")}
    for path in paths.values():
        with can.Logger(path) as writer:
            for msg in frames:
                writer.on_message_received(msg)
    return paths


def _cut_mid_line(data: bytes) -> bytes:
    """A candump log cut inside a line, after many whole lines."""
    lines = data.splitlines(keepends=True)
    return b"".join(lines[:40]) + lines[40][:12]


@pytest.mark.parametrize("ext", ["log", "asc", "blf"])
@pytest.mark.parametrize(("kind", "words"), [
    ("missing", ["no such log file"]),
    ("empty", ["is empty"]),
    ("garbage", ["--replay", "log file"]),
    ("text", ["--replay"]),
])
def test_a_log_that_cannot_be_replayed_is_one_line_exit_2(ext: str, kind: str, words: list[str],
                                                          tmp_path: Path) -> None:
    path = tmp_path / f"{kind}.{ext}"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "garbage":
        path.write_bytes(bytes((i * 97 + 13) % 256 for i in range(3000)))
    elif kind == "text":
        path.write_text("hello world\nthis is not a log\n")
    code, err = call(["dashboard", "--replay", str(path), "--speed", "max"])
    assert code == 2
    assert_one_line(err, "dualarm-hil dashboard: error:", *words)


@pytest.mark.parametrize("ext", ["log", "asc", "blf"])
def test_a_truncated_log_replays_what_it_holds_then_ends_with_one_line_exit_1(ext: str, tmp_path: Path,
                                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    import dualarm_hil.dashboard.app as app

    monkeypatch.setattr(app.Dashboard, "run", DASHBOARD_RUN)
    good = write_logs(tmp_path)[ext]
    data = good.read_bytes()
    cut = tmp_path / f"cut.{ext}"
    cut.write_bytes(_cut_mid_line(data) if ext == "log" else data[: len(data) // 2])
    code, err = call(["dashboard", "--replay", str(cut), "--speed", "max", "--refresh-hz", "50"])
    assert code == 1
    assert_one_line(err, f"the replay of {cut} broke off after")
    assert call(["dashboard", "--replay", str(good), "--speed", "max", "--refresh-hz", "50"]) == (0, "")


# --- property tests of the parsers ----------------------------------------------------------------------------------

FLOAT_TEXT = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(allow_nan=True, allow_infinity=True).map(lambda x: f"{x:.3e}"),
    st.sampled_from(["nan", "-nan", "inf", "+inf", "Infinity", "1e400", "-1e400", "1e-400", "0x10", "1_0", " 4 "]),
    st.text(max_size=12),
)


@settings(max_examples=300, deadline=None)
@given(text=FLOAT_TEXT, low=st.floats(-1e6, 1e6), width=st.floats(0, 1e6), low_open=st.booleans(),
       high_open=st.booleans())
def test_number_gives_a_finite_value_in_its_range_or_an_argument_type_error(text, low, width, low_open,
                                                                            high_open) -> None:
    high = low + width
    parse = number(low, high, low_open=low_open, high_open=high_open)
    try:
        value = parse(text)
    except argparse.ArgumentTypeError as exc:
        assert repr(text) in str(exc)
        return
    assert math.isfinite(value)
    assert (low < value if low_open else low <= value) and (value < high if high_open else value <= high)


@settings(max_examples=200, deadline=None)
@given(text=st.one_of(st.integers(-2**70, 2**70).map(str), st.text(max_size=8), FLOAT_TEXT),
       low=st.integers(-1000, 1000), width=st.integers(0, 10**6))
def test_integer_gives_a_whole_number_in_its_range_or_an_argument_type_error(text, low, width) -> None:
    try:
        value = integer(low, low + width)(text)
    except argparse.ArgumentTypeError as exc:
        assert repr(text) in str(exc)
        return
    assert isinstance(value, int) and low <= value <= low + width


PARSER = build_parser()


@settings(max_examples=200, deadline=None)
@given(text=FLOAT_TEXT, option=st.sampled_from([
    ("run", "--cycle-hz", "cycle_hz", 0.0, 1000.0), ("run", "--loss", "loss", 0.0, 1.0),
    ("run", "--t-max", "t_max", 0.0, 86400.0), ("run", "--jc-drift-ppm", "jc_drift_ppm", -1e5, 1e5),
    ("bus-load", "--simulate", "simulate", 0.0, 86400.0), ("dashboard", "--refresh-hz", "refresh_hz", 0.1, 100.0),
    ("sweep", "--t-max", "t_max", 0.0, 86400.0),
]))
def test_any_float_text_parses_in_range_or_is_one_usage_line_naming_the_option(text, option) -> None:
    command, flag, dest, low, high = option
    head = {"sweep": ["sweep", "--param", "loss", "--values", "0"]}.get(command, [command])
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            args = PARSER.parse_args([*head, f"{flag}={text}"])
        except SystemExit as exc:
            assert exc.code == 2
            assert_one_line(err.getvalue(), f"argument {flag}")
            return
    value = getattr(args, dest)
    assert math.isfinite(value) and low <= value <= high


@settings(max_examples=100, deadline=None)
@given(name=st.text(max_size=10))
def test_output_dir_returns_a_path_or_refuses_it(name: str) -> None:
    try:
        path = output_dir(name)
    except argparse.ArgumentTypeError:
        return
    assert isinstance(path, Path) and str(path).strip()
