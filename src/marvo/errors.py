"""The one exception type every known failure raises.

A ``MarvoError`` carries a one-line message that names the file (or argument) at fault and says how to
fix it. The CLI prints it without a traceback and exits with code 2.
"""


class MarvoError(Exception):
    """A user-facing error: one line, names what is wrong and the fix."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))
