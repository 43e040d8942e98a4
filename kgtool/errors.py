"""The one exception type a user ever sees: a clear, one-line message about their input."""


class KgtoolError(Exception):
    """A problem with the user's input or environment, reported as one line and exit code 2.

    Raise it with a message that names the file (and line or record) at fault; the CLI prints
    ``error: <message>`` and exits with ``exit_code``.
    """

    def __init__(self, message: str, exit_code: int = 2):
        super().__init__(message)
        self.exit_code = exit_code
