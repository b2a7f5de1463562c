"""Batch studies: create, read, cancel; the table (CSV, Parquet) and the figure."""

from __future__ import annotations

import logging
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Literal

from fastapi import APIRouter, HTTPException, Response

from planner.scenario import Scenario
from planner.study import ParquetUnavailableError, plot_study, write_table
from service.api.deps import Authorized, BatchDep, BatchesDep, Readable, StoreDep
from service.api.schemas import BatchIn, BatchView, JobCreated
from service.api.strict_json import StrictJSONRoute
from service.batches import BatchesFullError
from service.store import FINAL_BATCH_STATUSES

log = logging.getLogger("lowobs.api")
router = APIRouter(
    prefix="/v1/batches", tags=["batches"], route_class=StrictJSONRoute, dependencies=Readable
)
_MEDIA = {"csv": "text/csv", "parquet": "application/vnd.apache.parquet"}


@router.post(
    "", status_code=202, response_model=JobCreated, dependencies=Authorized,
    responses={429: {"description": "too many batches queued or running"}, 422: {}},
)  # fmt: skip
def create_batch(body: BatchIn, response: Response, batches: BatchesDep) -> JobCreated:
    """Queue a batch study: the scenario planned for each of the drawn variations."""
    try:
        batch = batches.submit(body.scenario, body.variations)
    except ValueError as exc:
        raise HTTPException(422, str(exc)) from exc
    except BatchesFullError as exc:
        raise HTTPException(429, str(exc), headers={"Retry-After": "60"}) from exc
    location = f"/v1/batches/{batch.id}"
    response.headers["Location"] = location
    log.info("batch queued", extra={"batch_id": batch.id,
                                    "variants": body.variations.count})  # fmt: skip
    return JobCreated(id=batch.id, status=batch.status, location=location)


@router.get("/{batch_id}", response_model=BatchView)
def get_batch(batch: BatchDep) -> BatchView:
    """Return the status, progress and, once it succeeded, the summary of a batch study."""
    return BatchView.of(batch)


@router.delete("/{batch_id}", response_model=BatchView, dependencies=Authorized)
def cancel_batch(batch: BatchDep, batches: BatchesDep, store: StoreDep) -> BatchView:
    """Cancel a batch: queued at once, running after the variants in flight (409 if over)."""
    if batch.status in FINAL_BATCH_STATUSES:
        raise HTTPException(409, f"batch {batch.id}: already {batch.status}")
    batches.cancel(batch.id)
    current = store.get_batch(batch.id)
    assert current is not None  # batches are never deleted
    return BatchView.of(current)


def _finished(batch: BatchDep) -> None:
    if batch.status != "succeeded":
        raise HTTPException(409, f"batch {batch.id}: status is {batch.status!r}, expected "
                            "'succeeded'")  # fmt: skip


@router.get("/{batch_id}/table", response_class=Response)
def batch_table(
    batch: BatchDep, store: StoreDep, format: Literal["csv", "parquet"] = "csv"
) -> Response:
    """Return the study's table: a row per variant, what was drawn for it and its figures."""
    _finished(batch)
    with TemporaryDirectory() as tmp:
        try:
            path = write_table(store.batch_rows(batch.id), Path(tmp) / f"table.{format}", format)
        except ParquetUnavailableError as exc:
            raise HTTPException(501, str(exc)) from exc
        return Response(
            path.read_bytes(), media_type=_MEDIA[format],
            headers={"Content-Disposition":
                     f'attachment; filename="lowobs-batch-{batch.id}.{format}"'},
        )  # fmt: skip


@router.get("/{batch_id}/figure", response_class=Response)
def batch_figure(batch: BatchDep, store: StoreDep) -> Response:
    """Draw the study's figure (PNG).

    Expected detections of the variants and of the nominal route, time against detections, and
    each leg's spread.
    """
    _finished(batch)
    assert batch.summary is not None
    name = Scenario.model_validate(batch.request["scenario"]).name
    with TemporaryDirectory() as tmp:
        path = plot_study(store.batch_rows(batch.id), batch.summary, Path(tmp) / "study.png",
                          f"{name} study")  # fmt: skip
        return Response(path.read_bytes(), media_type="image/png")
