"""numpy's hugepage advice: the command line turns it off for itself and its children, unless the
user chose through NUMPY_MADVISE_HUGEPAGE; importing the library changes nothing."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from deformap import hugepages
from deformap.cli.app import main


@pytest.fixture
def restore_advice():
    """Put numpy's advice back to what it was before the test (the switch returns the old value)."""
    setter = hugepages._advice_setter()
    if setter is None:
        pytest.skip("this numpy has no hugepage switch")
    before = setter(True)
    setter(before)
    yield setter
    setter(before)


def test_disable_turns_the_advice_off_and_tells_child_processes(monkeypatch, restore_advice):
    monkeypatch.delenv(hugepages.ENVIRONMENT_VARIABLE, raising=False)
    restore_advice(True)
    assert hugepages.disable_hugepage_advice() is True
    assert os.environ[hugepages.ENVIRONMENT_VARIABLE] == "0"
    assert restore_advice(False) is False  # the switch held "off"
    child = subprocess.run([sys.executable, "-c", "import os; print(os.environ['NUMPY_MADVISE_HUGEPAGE'])"],
                           capture_output=True, text=True, check=True)
    assert child.stdout.strip() == "0"


def test_a_users_setting_is_left_alone(monkeypatch, restore_advice):
    monkeypatch.setenv(hugepages.ENVIRONMENT_VARIABLE, "1")
    restore_advice(True)
    assert hugepages.disable_hugepage_advice() is False
    assert os.environ[hugepages.ENVIRONMENT_VARIABLE] == "1"
    assert restore_advice(True) is True  # still on


def test_the_command_line_disables_it(monkeypatch, restore_advice):
    monkeypatch.delenv(hugepages.ENVIRONMENT_VARIABLE, raising=False)
    restore_advice(True)
    with pytest.raises(SystemExit):
        main(["--version"])
    assert os.environ[hugepages.ENVIRONMENT_VARIABLE] == "0"
    assert restore_advice(True) is False


def test_importing_the_library_changes_nothing():
    env = {k: v for k, v in os.environ.items() if k != hugepages.ENVIRONMENT_VARIABLE}
    probe = ("\nimport os\ntry:\n    from numpy._core.multiarray import _set_madvise_hugepage as s\n"
             "except ImportError:\n    from numpy.core.multiarray import _set_madvise_hugepage as s\n"
             "print(os.environ.get('NUMPY_MADVISE_HUGEPAGE'), s(True))\n")

    def child(imports: str) -> list[str]:
        out = subprocess.run([sys.executable, "-c", imports + probe], capture_output=True, text=True, check=True,
                             env=env)
        return out.stdout.split()

    assert child("import deformap, deformap.retrieval, deformap.methods; ") == child("import numpy; ")
    assert child("import deformap; ")[0] == "None"
