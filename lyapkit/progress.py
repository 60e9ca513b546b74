"""A progress bar on stderr for long work, shown only on a terminal.

Design decision 11: work longer than a second or two shows progress on
stderr, and only when stderr is a terminal, so tests, pipes, CI logs and
``--format json`` output never see it. ``LYAPKIT_PROGRESS=1`` forces the bar
on, ``LYAPKIT_PROGRESS=0`` forces it off.
"""

from __future__ import annotations

import contextlib
import os
import sys
from typing import Callable, Iterator

__all__ = ["progress", "progress_enabled"]


def progress_enabled() -> bool:
    """Whether a progress bar would be shown on stderr now.

    Returns
    -------
    bool
        ``LYAPKIT_PROGRESS`` if it is ``0`` or ``1``, else whether stderr is
        a terminal.

    Examples
    --------
    >>> import os
    >>> os.environ["LYAPKIT_PROGRESS"] = "0"
    >>> progress_enabled()
    False
    >>> del os.environ["LYAPKIT_PROGRESS"]
    """
    forced = os.environ.get("LYAPKIT_PROGRESS", "").strip()
    if forced in ("0", "1"):
        return forced == "1"
    try:
        return bool(sys.stderr.isatty())
    except (AttributeError, ValueError):  # closed or replaced stderr
        return False


def _noop(amount: float = 1) -> None:
    return None


@contextlib.contextmanager
def progress(total: float | None, description: str) -> Iterator[Callable[[float], None]]:
    """Show a progress bar on stderr while the block runs.

    Parameters
    ----------
    total : float or None
        The amount of work (links, boxes, steps); None for an unknown total.
    description : str
        What is being done, shown left of the bar.

    Yields
    ------
    callable
        ``advance(amount=1)``, to call as work is done. It does nothing
        when the bar is off (stderr not a terminal, or ``LYAPKIT_PROGRESS=0``).

    Examples
    --------
    >>> with progress(3, "links") as advance:
    ...     for _ in range(3):
    ...         advance()
    """
    if not progress_enabled():
        yield _noop
        return
    from rich.console import Console
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress,
                               TextColumn, TimeElapsedColumn)

    console = Console(file=sys.stderr, force_terminal=True)
    columns = [TextColumn("{task.description}"), BarColumn()]
    if total is not None and float(total).is_integer():
        columns.append(MofNCompleteColumn())
    elif total is None:  # an unknown total: how much is done (boxes, steps) still shows that work goes on
        columns.append(TextColumn("{task.completed:,.0f} done"))
    columns.append(TimeElapsedColumn())
    with Progress(*columns, console=console, transient=True) as bar:
        task = bar.add_task(description, total=total)

        def advance(amount: float = 1) -> None:
            bar.advance(task, amount)

        yield advance
