"""Signals for tests that interrupt a child process as a terminal's Ctrl-C would."""

from __future__ import annotations

import signal


def interruptible() -> None:
    """``preexec_fn`` for a child process a test sends SIGINT: SIGINT back to its default.

    A job a non-interactive shell starts in the background (``cmd &``) inherits SIGINT ignored,
    and a Python started so installs no KeyboardInterrupt handler: a Ctrl-C test run under such a
    shell would fail for the shell's sake, not the code's. Runs in the child, before exec.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)
