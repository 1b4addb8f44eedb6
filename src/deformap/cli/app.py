"""The ``deformap`` entry point: registers each command module and maps errors to exit codes.

Exit codes: 0 success; 2 bad input or usage (one-line message, no traceback); 1 internal error;
130 interrupted (Ctrl-C).
Each command module exposes ``register(group)`` adding its click command; heavy libraries are
imported inside the commands so that ``deformap --help`` stays fast.
"""

from __future__ import annotations

import importlib
import sys

import click

from deformap import __version__
from deformap.errors import DeformapError, InputError

COMMAND_MODULES = ("world", "retrieve", "match", "evaluate", "demo", "bench", "features", "importing", "exporting", "merge",
                   "solve")


@click.group(
    name="deformap",
    context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100},
)
@click.version_option(__version__, prog_name="deformap")
def cli() -> None:
    """Deformable map matching for uncertain loop-less robot maps.

    Retrieve image correspondences between a query and a reference map, merge the two maps,
    deform them with pose-graph SLAM and rank the matching hypotheses. Distances are in metres,
    angles in radians; map files are deformap .npz archives (see the README).
    """


def _register_commands() -> None:
    for name in COMMAND_MODULES:
        importlib.import_module(f"deformap.cli.{name}").register(cli)


_register_commands()


def fail(message: str, code: int) -> None:
    """Print a one-line error to stderr and exit with ``code``."""
    first_line = " ".join(str(message).split())
    print(f"deformap: error: {first_line}", file=sys.stderr)
    raise SystemExit(code)


# click >= 8.2 raises this for a group called without a command; older click prints the help itself.
_NO_ARGS_IS_HELP: tuple[type[BaseException], ...] = tuple(
    e for e in (getattr(click.exceptions, "NoArgsIsHelpError", None),) if e is not None)


def main(argv: list[str] | None = None) -> None:
    """Run the CLI; bad input exits 2 with one line, internal errors exit 1."""
    from deformap.hugepages import disable_hugepage_advice

    disable_hugepage_advice()  # steadier retrieval times (deformap.hugepages)
    try:
        cli.main(args=argv, prog_name="deformap", standalone_mode=False)
    except click.exceptions.Exit as exc:
        raise SystemExit(exc.exit_code) from None
    except click.exceptions.Abort as exc:
        # click turns Ctrl-C (KeyboardInterrupt) into Abort; it is still an interrupt: 130
        cause = exc.__cause__
        if isinstance(cause, KeyboardInterrupt):
            fail("interrupted" + (f": {cause}" if str(cause) else ""), 130)
        fail("aborted", 1)
    except _NO_ARGS_IS_HELP as exc:  # bare ``deformap``: the help text, as click prints it
        exc.show()
        raise SystemExit(2) from None
    except click.ClickException as exc:
        # A usage error (a folder given for a file, a value out of range) is bad input like any
        # other: one line, pointing at the command's help rather than printing the usage block.
        ctx = getattr(exc, "ctx", None)
        hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        fail(exc.format_message() + hint, 2)
    except InputError as exc:
        fail(str(exc), 2)
    except DeformapError as exc:
        fail(str(exc), 1)
    except KeyboardInterrupt as exc:  # Ctrl-C: 130, with what was kept and how to go on where known
        fail("interrupted" + (f": {exc}" if str(exc) else ""), 130)
    except Exception as exc:  # an internal error: say what it was, on one line
        fail(f"internal error: {type(exc).__name__}: {exc}", 1)
    raise SystemExit(0)


if __name__ == "__main__":
    main()
