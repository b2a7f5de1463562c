"""What the commands read besides their arguments: a plan file, the MAVLink signing key."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from planner.document import PlanDocument


def read_plan_file(path: str) -> PlanDocument:
    """Read a plan JSON file (what ``lowobs plan --json`` wrote); errors name ``PLAN_JSON``."""
    from service.mavlink.conversion import ConversionError, read_plan

    try:
        document = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ConversionError(f"PLAN_JSON: cannot read {path!r} as JSON ({exc})") from exc
    if not isinstance(document, dict):
        raise ConversionError(f"PLAN_JSON: got a {type(document).__name__}, expected an object")
    return read_plan(document)


def signing_key_from(passphrase: str | None) -> bytes | None:
    """Return the signing key of ``--signing-passphrase``, else of ``LOWOBS_SIGNING_PASSPHRASE``."""
    from service.mavlink.link import signing_key
    from service.settings import Settings

    return signing_key(passphrase) if passphrase else Settings().signing_key()
