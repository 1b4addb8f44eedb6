"""The CLI entry point: exit codes and one-line errors."""

from __future__ import annotations

import pytest

from deformap.cli.app import fail, main


def test_help_exits_zero(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    assert "Deformable map matching" in capsys.readouterr().out


def test_unknown_command_is_a_usage_error() -> None:
    with pytest.raises(SystemExit) as info:
        main(["no-such-command"])
    assert info.value.code == 2


def test_fail_prints_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        fail("bad\nvalue   here", 2)
    assert info.value.code == 2
    assert capsys.readouterr().err == "deformap: error: bad value here\n"


def test_usage_errors_are_one_line(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    # A folder where a map file is expected: click's own check, reported like every other input error.
    with pytest.raises(SystemExit) as info:
        main(["retrieve", str(tmp_path), str(tmp_path)])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("deformap: error: ")
    assert str(tmp_path) in err and "is a directory" in err and "deformap retrieve --help" in err


def test_bare_command_prints_the_help(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main([])
    captured = capsys.readouterr()
    text = captured.out + captured.err
    assert "Usage: deformap" in text and "Commands:" in text and "deformap: error" not in text


def test_every_option_is_documented_and_arguments_are_named_as_in_the_spec() -> None:
    import click

    from deformap.cli.app import cli

    for name, command in cli.commands.items():
        for param in command.params:
            if isinstance(param, click.Option):
                assert param.help, f"{name} {param.opts}: no help text"
                if not param.is_flag and not param.required and param.default is not None:
                    assert param.show_default or "default" in param.help.lower(), f"{name} {param.opts}: default hidden"
    usage = {name: " ".join(p.make_metavar(click.Context(c)) for p in c.params if isinstance(p, click.Argument))
             for name, c in cli.commands.items()}
    assert usage["retrieve"] == usage["match"] == "QUERY REF"
    assert usage["evaluate"] == "MATCH_FILE QUERY REF"


@pytest.mark.parametrize("argv", [["demo", "--seed", "-1"], ["features", "x.png", "-o", "x.npz", "--batch", "0"]])
def test_out_of_range_counts_are_usage_errors(argv, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert "is not in the range" in capsys.readouterr().err
