"""The one exception type a user ever sees: a clear, one-line message about their input."""

# Line breaks (everything str.splitlines splits on) and other control characters of a hostile file's content
# (an image key, a token, a file name) shown escaped, so a message stays one line and cannot drive the terminal.
_ESCAPES = str.maketrans({c: repr(c)[1:-1] for c in
                          [chr(i) for i in range(32) if chr(i) != "\t"] + ["\x7f"] + [chr(i) for i in range(0x80, 0xa0)]
                          + ["\u2028", "\u2029"]})


def one_line(text: str) -> str:
    """``text`` with line breaks and control characters escaped (``\\n``, ``\\x1b``, ...)."""
    return text.translate(_ESCAPES)


class KgtoolError(Exception):
    """A problem with the user's input or environment, reported as one line and exit code 2.

    Raise it with a message that names the file (and line or record) at fault; the CLI prints
    ``error: <message>`` and exits with ``exit_code``. Line breaks and control characters in the message
    (quoted from a user's file) are escaped, so it is always one line.
    """

    def __init__(self, message: str, exit_code: int = 2):
        super().__init__(one_line(str(message)))
        self.exit_code = exit_code
