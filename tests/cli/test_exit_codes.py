"""The README's exit-code contract, on any command: 0 success, 2 bad input, 1 internal error,
130 interrupted (Ctrl-C), each failure one line on stderr and no traceback."""

from __future__ import annotations

import pytest

from deformap.cli.app import main
from deformap.errors import MapFileError


def _run(argv: list[object], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in argv])
    return int(info.value.code), capsys.readouterr().err


@pytest.mark.parametrize("raised,code,words", [
    (KeyboardInterrupt(), 130, "interrupted"),
    (MapFileError("x.npz", "poses", "bad"), 2, "x.npz: field 'poses': bad"),
    (RuntimeError("solver exploded"), 1, "internal error: RuntimeError: solver exploded"),
])
def test_each_kind_of_failure_has_its_code_and_one_line(tmp_path, capsys, monkeypatch, raised, code, words) -> None:
    import deformap.synthetic.world as world

    def fail(*args: object, **kwargs: object) -> None:
        raise raised

    monkeypatch.setattr(world, "build_world", fail)
    got, err = _run(["world", "--out", tmp_path / "w", "--descriptor-dim", 4], capsys)
    lines = [line for line in err.splitlines() if line.strip()]
    assert got == code
    assert lines[-1].startswith("deformap: error: ") and words in lines[-1]
    assert "Traceback" not in err


def test_usage_errors_are_2(capsys) -> None:
    assert _run(["match"], capsys)[0] == 2
    assert _run(["no-such-command"], capsys)[0] == 2
    assert _run(["--version"], capsys)[0] == 0
