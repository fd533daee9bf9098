"""The two kinds of failure the command line tells apart (DESIGN.md, exit codes).

``BadInput`` (exit 2): the user's files or options are wrong; the message names the file, field
or line and what was expected.  ``RunFailed`` (exit 1): the input was fine but the run or a check
failed; the log is still written and marked.
"""


class BadInput(Exception):
    """Bad input: exit code 2, a one-line message, no traceback."""


class RunFailed(Exception):
    """The run or a check failed: exit code 1."""
