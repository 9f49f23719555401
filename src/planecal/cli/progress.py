"""A progress bar for long-running commands: shown on a terminal, silent when piped or --quiet.

Usage::

    with progress(total, "montecarlo", quiet=args.quiet, unit="trial") as update:
        run(..., progress=update)   # update(k) advances by k; update is None when silent
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator
from typing import TextIO


@contextlib.contextmanager
def progress(total: int | None, desc: str, *, quiet: bool = False, unit: str = "it",
             stream: TextIO | None = None) -> Iterator[Callable[[int], object] | None]:
    """Yield ``update(k)`` driving a tqdm bar on ``stream`` (default stderr), or None.

    The bar is shown only when ``stream`` is a terminal and ``quiet`` is false, so piped
    output and logs stay clean. The bar is closed on any exit, including Ctrl-C.
    """
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    if quiet or not (callable(isatty) and isatty()):
        yield None
        return
    from tqdm import tqdm  # heavy: only when a bar is shown on a terminal

    bar = tqdm(total=total, desc=desc, unit=unit, file=stream, dynamic_ncols=True,
               leave=False)
    try:
        yield bar.update
    finally:
        bar.close()
