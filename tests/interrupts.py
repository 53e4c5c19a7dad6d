"""Test aid: start a process that a SIGINT interrupts, however the test run itself was started.

A shell starts a background job with SIGINT ignored, the ignore is inherited across fork and exec, and Python
then installs no KeyboardInterrupt handler: a test run launched in the background (``nohup … &``, a CI runner's
job) would see every Ctrl-C test hang or run to its end. Children started with ``preexec_fn=default_sigint``
get the default disposition back, as a terminal gives them.
"""

from __future__ import annotations

import signal


def default_sigint() -> None:
    """``preexec_fn`` for subprocess.Popen: SIGINT back to its default, so the child's Python handles it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
