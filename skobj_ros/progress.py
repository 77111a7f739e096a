"""
The progress bar of every long job: on stderr where a person watches, nothing elsewhere.

Commands and the libraries below them (evaluation, offline inference,
replay) share this one rule, so stdout stays the command's output.
"""

import sys


def progress(iterable=None, total=None, desc=None, unit='it', quiet=False):
    """
    Return a tqdm progress bar on stderr over ``iterable``, off with ``quiet`` or without a TTY.

    One rule for every long command: a bar where a person watches, nothing
    in logs, pipes and tests (stdout stays the command's output).
    """
    from tqdm import tqdm  # loaded where a bar is wanted: --help and errors stay cheap
    return tqdm(iterable, total=total, desc=desc, unit=unit, file=sys.stderr, leave=False,
                disable=quiet or not sys.stderr.isatty(), dynamic_ncols=True)
