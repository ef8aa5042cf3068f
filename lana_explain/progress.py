"""Progress that never falls silent: a tqdm bar that redraws at least every `TICK` seconds while it is open.

A bar is updated when a unit of work ends (an episode, a batch); a unit can take longer than a user should
wait without a sign of life. `progress_bar(...)` yields a tqdm bar whose elapsed time is redrawn by a
daemon thread every `TICK` s in a terminal (a notebook's widget bar is left to the widget), and
`bar.set_postfix_str(...)` says what runs now ("LANA_mt step 4", "reports 32/160"). `status(bar)` gives
the callback the Explainer's runs accept (`Explainer.run_batch(..., progress=...)`).
"""
from __future__ import annotations

import threading
from contextlib import contextmanager
from typing import Callable, Iterator

from tqdm.auto import tqdm

__all__ = ["TICK", "progress_bar", "status"]

#: seconds between two redraws of an open bar in a terminal
TICK = 0.5


@contextmanager
def progress_bar(total: int | None = None, desc: str = "", disable: bool = False, **kwargs) -> Iterator[tqdm]:
    """A tqdm bar (module docstring), closed on leaving the block."""
    bar = tqdm(total=total, desc=desc, disable=disable, **kwargs)
    stop = threading.Event()
    ticker = None
    if not disable and not hasattr(bar, "container"):       # a terminal bar (a notebook's has a widget container)
        def tick() -> None:
            while not stop.wait(TICK):
                bar.refresh()

        ticker = threading.Thread(target=tick, name=f"progress:{desc}", daemon=True)
        ticker.start()
    try:
        yield bar
    finally:
        stop.set()
        if ticker is not None:
            ticker.join()
        bar.close()


def status(bar: tqdm, prefix: str = "") -> Callable[[str], None]:
    """A callback that shows its message after the bar (`prefix` first)."""
    def say(message: str) -> None:
        bar.set_postfix_str(f"{prefix}{message}", refresh=True)

    return say
