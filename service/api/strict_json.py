"""Request bodies as RFC 8259 JSON: no NaN, no Infinity, no number that overflows to infinity.

Python's ``json.loads`` (which FastAPI uses) takes ``NaN``, ``Infinity`` and ``1e400`` (as inf);
the 422 that pydantic then raised echoed the value, which JSON cannot carry, and the answer was
a 500. :class:`StrictJSONRoute` parses each JSON body strictly first and answers 422 naming what
it refused; nothing non-finite reaches a model.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Coroutine
from typing import Any

from fastapi import Request, Response
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute

__all__ = ["NonFiniteNumberError", "StrictJSONRoute", "parse_strict_json"]


class NonFiniteNumberError(ValueError):
    """A number JSON cannot hold."""


def _constant(name: str) -> Any:
    raise NonFiniteNumberError(f"got {name}, which is not JSON (RFC 8259 has no {name})")


def _finite(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise NonFiniteNumberError(f"got {text[:40]}, which is beyond a double's range")
    return value


def parse_strict_json(body: bytes) -> Any:
    """Parse ``body`` as JSON, refusing NaN, Infinity and numbers that overflow a double."""
    return json.loads(body, parse_constant=_constant, parse_float=_finite)


class StrictJSONRoute(APIRoute):
    """An APIRoute whose JSON bodies are parsed strictly before FastAPI reads them."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        """Return FastAPI's handler behind a strict parse of any JSON body."""
        handler = super().get_route_handler()

        async def strict(request: Request) -> Response:
            if request.headers.get("content-type", "").startswith("application/json"):
                body = await request.body()  # cached: FastAPI reads the same bytes next
                if body:
                    try:
                        parse_strict_json(body)
                    except NonFiniteNumberError as exc:
                        return JSONResponse({"detail": f"body: {exc}"}, status_code=422)
                    except ValueError:
                        pass  # malformed JSON: FastAPI's own 422 names where
            return await handler(request)

        return strict
