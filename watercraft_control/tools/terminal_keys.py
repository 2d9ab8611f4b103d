"""Single key presses from a terminal (or any stream), for the operator tools' keys."""


def terminal_keys(stream):
    """Yield the characters of ``stream`` one at a time until it ends.

    On a terminal the keys arrive as pressed (cbreak mode, no Enter needed) and the
    terminal's settings are restored when the generator is closed; any other stream (a pipe,
    a script, ``io.StringIO`` in tests) is read as it is.
    """
    if hasattr(stream, 'isatty') and stream.isatty():
        import termios
        import tty
        fd = stream.fileno()
        saved = termios.tcgetattr(fd)
        tty.setcbreak(fd)
        try:
            yield from iter(lambda: stream.read(1), '')
        finally:
            termios.tcsetattr(fd, termios.TCSADRAIN, saved)
    else:
        yield from iter(lambda: stream.read(1), '')
