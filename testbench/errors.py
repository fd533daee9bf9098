"""The two kinds of failure the command line tells apart (DESIGN.md, exit codes).

``BadInput`` (exit 2): the user's files or options are wrong; the message names the file, field
or line and what was expected.  ``RunFailed`` (exit 1): the input was fine but the run or a check
failed; the log is still written and marked.  ``Interrupted`` (exit 130): a signal stopped it.
"""


class BadInput(Exception):
    """Bad input: exit code 2, a one-line message, no traceback."""


class RunFailed(Exception):
    """The run or a check failed: exit code 1."""


class Interrupted(KeyboardInterrupt):
    """A signal (SIGINT, SIGTERM, SIGHUP) stopped the command: exit code 130.

    A subclass on purpose: CPython marks an exception of exactly KeyboardInterrupt that leaves
    code run by exec (a dataclass or a named tuple being made, at any import) as unhandled even
    when it is caught further up, and then ends the process by SIGINT whatever main returned
    (returncode -2 where 130 was meant).  Every ``except KeyboardInterrupt`` still catches it."""
