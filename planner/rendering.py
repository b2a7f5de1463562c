r"""One figure at a time, with labels taken as written: how every PNG of lowobs is drawn.

Matplotlib is not thread-safe (pyplot's figure manager and rcParams are global): the API drew
PNG exports from its thread pool and 6 of 12 concurrent ones failed. And a label with ``$`` in
it (a radar named ``$\frac$``) is parsed as mathtext and raises. :func:`rendering` holds one
process-wide lock for the whole of a drawing, and every text a user wrote goes through
:func:`literal`. (Turning mathtext off instead also printed log axes' tick labels as their
source, ``$\mathdefault{10^{-3}}$``.)
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import ParamSpec, TypeVar

import matplotlib

_LOCK = threading.RLock()
P = ParamSpec("P")
R = TypeVar("R")


@contextmanager
def rendering() -> Iterator[None]:
    """Draw inside this: one drawing at a time in the process, rcParams its own."""
    with _LOCK, matplotlib.rc_context():
        yield


def literal(text: str) -> str:
    """Return ``text`` (a name a user chose) escaped so that matplotlib draws it as written."""
    return text.replace("$", r"\$")


def rendered(draw: Callable[P, R]) -> Callable[P, R]:
    """Decorate a drawing function so that it runs inside :func:`rendering`."""

    @functools.wraps(draw)
    def locked(*args: P.args, **kwargs: P.kwargs) -> R:
        with rendering():
            return draw(*args, **kwargs)

    return locked
