"""Error text for users: one line per failure, so logs and refusals stay readable."""


def one_line(exc):
    """
    Return ``'Type: first line of the message'`` for an exception.

    Tools report a failure as one line (a bag that cannot be read, a
    backend passed over); the first line of a message is the part that
    names the problem, the rest is usually a traceback or a dump.
    """
    text = str(exc).strip().splitlines()
    return f'{type(exc).__name__}: {text[0]}' if text else type(exc).__name__
