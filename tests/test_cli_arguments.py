"""The option validators of `dualarm_hil.cli.arguments` at their edges: each bound taken, the next value past it
refused with a message that names the range, and the folder checks of ``--out``."""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

import pytest

from dualarm_hil.cli import UserError
from dualarm_hil.cli.arguments import (
    MAX_SEED,
    MAX_T_MAX_S,
    OneLineParser,
    fmt,
    integer,
    make_out_dir,
    number,
    output_dir,
    probability,
    retype,
    seed,
    t_max,
)


def refused(parse, text: str) -> str:
    with pytest.raises(argparse.ArgumentTypeError) as err:
        parse(text)
    return str(err.value)


@pytest.mark.parametrize(("x", "text"), [(1e6, "1e6"), (1.5e-5, "1.5e-5"), (2.5e20, "2.5e20"), (1e-10, "1e-10"),
                                         (250.0, "250"), (0.5, "0.5"), (-3e-7, "-3e-7")])
def test_numbers_in_messages_are_written_without_exponent_padding(x: float, text: str) -> None:
    assert fmt(x) == text


# -- the three ranges the issue found widened: --loss, --seed, --t-max ----------------------------------------------
def test_loss_takes_0_and_1_and_refuses_just_outside() -> None:
    assert (probability("0"), probability("1")) == (0.0, 1.0)
    for text in ("1.000001", "-1e-9", "nan", "inf"):
        assert refused(probability, text) == f"must be a finite number in [0, 1], got {text!r}"


def test_a_seed_takes_0_to_2_to_the_32_less_1_and_refuses_2_to_the_32() -> None:
    assert MAX_SEED == 2**32 - 1
    assert (seed("0"), seed(str(MAX_SEED))) == (0, MAX_SEED)
    assert refused(seed, str(2**32)) == f"must be in 0..{MAX_SEED}, got '{2**32}'"
    assert refused(seed, "-1") == f"must be in 0..{MAX_SEED}, got '-1'"


def test_t_max_takes_a_day_and_refuses_zero_and_a_day_and_a_millisecond() -> None:
    assert MAX_T_MAX_S == 86_400.0
    assert (t_max("86400"), t_max("1e-9")) == (86_400.0, 1e-9)
    assert refused(t_max, "0") == "must be a finite number in (0, 86400] s, got '0'"
    assert refused(t_max, "86400.001") == "must be a finite number in (0, 86400] s, got '86400.001'"


# -- number() ----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("kwargs", "inside", "outside", "where"), [
    (dict(low=0.0, high=1000.0, low_open=True, unit="Hz"), ["1e-9", "1000"], ["0", "1000.0001"], "(0, 1000] Hz"),
    (dict(low=0.0, high=10.0, high_open=True), ["0", "9.999"], ["-0.001", "10"], "[0, 10)"),
    (dict(low=-1.0, high=1.0, low_open=True, high_open=True), ["-0.999", "0.999"], ["-1", "1"], "(-1, 1)"),
    (dict(low=0.0), ["0", "1e300"], ["-1e-300", "1e400"], ">= 0"),
    (dict(low=0.0, low_open=True, unit="ms"), ["1e-300"], ["0", "-5"], "> 0 ms"),
    (dict(high=5.0), ["-1e300", "5"], ["5.0001", "-inf"], "<= 5"),
    (dict(high=5.0, high_open=True), ["4.9"], ["5"], "< 5"),
])
def test_a_number_takes_its_interval_and_refuses_each_side_naming_it(kwargs: dict, inside: list[str],
                                                                    outside: list[str], where: str) -> None:
    parse = number(**kwargs)
    assert parse.__name__ == "number"
    for text in inside:
        assert parse(text) == float(text)
    for text in outside:
        assert refused(parse, text) == f"must be a finite number in {where}, got {text!r}"
    assert refused(parse, "nan") == f"must be a finite number in {where}, got 'nan'"
    assert refused(parse, "ten") == f"expected a number in {where}, got 'ten'"


def test_a_number_with_no_bounds_refuses_only_what_is_not_finite() -> None:
    parse = number()
    assert parse("-1e308") == -1e308
    assert refused(parse, "-inf") == "must be a finite number in (-inf, inf), got '-inf'"


# -- integer() ---------------------------------------------------------------------------------------------------
def test_an_integer_takes_both_ends_of_its_range_and_refuses_the_next_ones() -> None:
    parse = integer(1, 14, unit="counts")
    assert parse.__name__ == "integer"
    assert (parse("1"), parse(" 14 "), parse("007")) == (1, 14, 7)
    for text in ("0", "15"):
        assert refused(parse, text) == f"must be in 1..14 counts, got {text!r}"
    for text in ("1.0", "0x5", "", "1e3"):
        assert refused(parse, text) == f"expected a whole number in 1..14 counts, got {text!r}"


def test_an_integer_without_a_unit_names_its_range_alone() -> None:
    assert refused(integer(0, 3), "4") == "must be in 0..3, got '4'"


# -- --out -------------------------------------------------------------------------------------------------------
def test_an_output_folder_may_exist_or_be_made_under_a_writable_folder(tmp_path: Path) -> None:
    assert output_dir(str(tmp_path)) == tmp_path
    assert output_dir(str(tmp_path / "a" / "b")) == tmp_path / "a" / "b"
    assert not (tmp_path / "a").exists()  # judged, not made


def test_an_output_folder_that_is_empty_a_file_or_under_a_file_is_refused(tmp_path: Path) -> None:
    (tmp_path / "f").write_text("x")
    assert refused(output_dir, " ") == "must name a folder, got ''"
    assert refused(output_dir, str(tmp_path / "f")) == f"{str(tmp_path / 'f')!r} is a file, not a folder"
    assert refused(output_dir, str(tmp_path / "f" / "g")) == (
        f"{str(tmp_path / 'f' / 'g')!r} is under the file {str(tmp_path / 'f')!r}, not under a folder")
    assert refused(output_dir, "a\0b") == "cannot use 'a\\x00b' as a folder: it holds a NUL byte"


def test_an_output_folder_under_a_folder_it_may_not_write_is_refused(tmp_path: Path, monkeypatch) -> None:
    """os.access answered as for a user without write permission (the suite may run as root, who has it)."""
    monkeypatch.setattr(os, "access", lambda path, mode: Path(path) != tmp_path or not mode & os.W_OK)
    assert refused(output_dir, str(tmp_path / "run")) == f"cannot write in {str(tmp_path)!r} (permission denied)"


def test_an_output_folder_whose_name_is_too_long_is_refused_with_the_reason(tmp_path: Path) -> None:
    name = str(tmp_path / ("x" * 300))
    assert refused(output_dir, name) == f"cannot use {name!r} as a folder: [Errno 36] File name too long: {name!r}"


def test_the_run_folder_is_made_with_its_parents_and_a_failure_is_one_line(tmp_path: Path) -> None:
    assert make_out_dir(tmp_path / "x" / "y") == tmp_path / "x" / "y" and (tmp_path / "x" / "y").is_dir()
    assert make_out_dir(tmp_path / "x" / "y") == tmp_path / "x" / "y"  # already there: fine
    (tmp_path / "f").write_text("x")
    with pytest.raises(UserError, match=r"^--out '.*/f/run': cannot make the folder: (Not a directory|File exists)$"):
        make_out_dir(tmp_path / "f" / "run")


# -- the parser --------------------------------------------------------------------------------------------------
def test_a_usage_error_is_one_line_naming_the_program_and_help(capsys) -> None:
    p = OneLineParser(prog="dualarm-hil run")
    p.add_argument("--loss", type=probability)
    with pytest.raises(SystemExit) as exit_:
        p.parse_args(["--loss", "2"])
    assert exit_.value.code == 2
    assert capsys.readouterr().err == ("dualarm-hil run: error: argument --loss: must be a finite number in [0, 1], "
                                       "got '2' (see dualarm-hil run --help)\n")


def test_a_value_that_begins_with_a_dash_gets_the_equals_hint(capsys) -> None:
    p = OneLineParser(prog="x")
    p.add_argument("--offset", "-o", type=number())
    with pytest.raises(SystemExit):
        p.parse_args(["--offset", "-x"])
    err = capsys.readouterr().err
    assert err == ("x: error: argument --offset/-o: expected one argument (a value that begins with '-' goes as "
                   "--offset=VALUE) (see x --help)\n")


def test_retype_gives_an_option_a_validating_type() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--rate", type=float)
    retype(p, "--rate", number(0.0, 1.0))
    assert p.parse_args(["--rate", "0.5"]).rate == 0.5
    assert math.isclose(p.parse_args(["--rate", "1"]).rate, 1.0)
    with pytest.raises(SystemExit):
        p.parse_args(["--rate", "2"])
