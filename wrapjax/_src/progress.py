"""Progress bars for long runs (tqdm), one home for how they are made.

In a Jupyter kernel `tqdm.auto` draws a widget, which needs `ipywidgets`; without it tqdm
warns ("IProgress not found") on every bar. The plain text bar is used then instead.
"""

from __future__ import annotations

import importlib.util

__all__ = ["progress_bar"]


def progress_bar(
    *, total: int, desc: str, unit: str = "it", disable: bool = False, leave: bool = True
):
    """A tqdm progress bar on stderr (a widget in notebooks where ipywidgets is installed).

    Args:
        total: number of units of work.
        desc: the label in front of the bar.
        unit: the name of one unit.
        disable: no bar at all (nothing is printed).
        leave: keep the finished bar on screen.

    Returns:
        A tqdm instance (use as a context manager; `update(k)` after each piece).
    """
    if importlib.util.find_spec("ipywidgets") is not None:
        from tqdm.auto import tqdm
    else:
        from tqdm.std import tqdm
    return tqdm(total=total, desc=desc, unit=unit, disable=disable, leave=leave)
