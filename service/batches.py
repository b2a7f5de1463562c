"""Batch studies in the service: one at a time per replica, on the planning executor.

A posted batch is stored queued; the replica's batch thread claims it (of several replicas on
one store, one does), draws its variants, plans those without a row yet on the executor
(:class:`service.study_runner.StudyRunner`) and stores each row as it comes, with the batch's
progress. At the end the nominal route is scored among every variant's radars, the finished
table replaces the rows and the summary is stored. A replica that stops mid-batch leaves it
running; whoever takes it over (:meth:`service.store.Store.recover`) plans only what is missing.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

from planner.scenario import Scenario
from planner.study import Variant, Variations, draw_variants, finish_table
from service.store import STORE_ERRORS, BatchRecord, Store
from service.study_runner import Outcome, StudyRunner

log = logging.getLogger("lowobs.batches")
#: How often the batch thread looks for queued batches and a running one's cancel flag (s).
SCAN_S = 1.0
#: Progress is written at most this often (s), and at the end.
PROGRESS_S = 0.5
#: Batches queued or running at once, for the whole store: more is a 429.
MAX_ACTIVE_BATCHES = 16


class BatchesFullError(Exception):
    """As many batches are queued or running as the service takes."""


class BatchQueue:
    """Runs the store's queued batches one after another in a thread of this replica."""

    def __init__(self, store: Store, runner: StudyRunner) -> None:
        self.store = store
        self.runner = runner
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._cancel_here: set[str] = set()
        self._thread = threading.Thread(target=self._loop, name="batches", daemon=True)

    def start(self) -> None:
        """Start the batch thread."""
        self._thread.start()

    def shutdown(self) -> None:
        """Stop after the variants in flight (the batch stays running, for recovery)."""
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout=30.0)
        self.runner.close()

    def submit(self, scenario: Scenario, variations: Variations) -> BatchRecord:
        """Store a new queued batch (checked: its variants can be drawn) and wake the thread.

        Raises
        ------
        ValueError
            The variations do not fit the scenario (a top speed below its lowest), named.
        BatchesFullError
            :data:`MAX_ACTIVE_BATCHES` are queued or running.
        """
        draw_variants(
            scenario, variations.model_copy(update={"count": 1, "include_nominal": False})
        )
        if len(self.store.batches_with_status("queued", "running")) >= MAX_ACTIVE_BATCHES:
            raise BatchesFullError(f"{MAX_ACTIVE_BATCHES} batches are queued or running")
        record = self.store.create_batch({
            "scenario": scenario.model_dump(mode="json"),
            "variations": variations.model_dump(mode="json"),
        })  # fmt: skip
        self._wake.set()
        return record

    def cancel(self, batch_id: str) -> bool:
        """Cancel a queued batch, or stop a running one (here, or flagged for its replica)."""
        self._cancel_here.add(batch_id)
        return self.store.cancel_batch(batch_id) is not None

    # -- the thread ------------------------------------------------------------------------------
    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                for queued in self.store.batches_with_status("queued"):
                    if self._stop.is_set():
                        return
                    claimed = self.store.claim_batch(queued.id)
                    if claimed is not None:
                        self._run(claimed)
            except STORE_ERRORS as exc:  # the store is down: look again later
                log.error("store failing in the batch thread: %s", exc)
            self._wake.wait(SCAN_S)
            self._wake.clear()

    def _run(self, batch: BatchRecord) -> None:
        scenario = Scenario.model_validate(batch.request["scenario"])
        variations = Variations.model_validate(batch.request["variations"])
        variants = draw_variants(scenario, variations)
        kept = self.store.batch_rows(batch.id)  # a batch taken over resumes from these
        done = {int(row["variant"]) for row in kept}
        todo = [v for v in variants if v.index not in done]
        failed = sum(not row.get("succeeded") for row in kept)
        state = {"done": len(done), "failed": failed, "written": 0.0, "looked": 0.0}
        nominal = batch.nominal_plan
        log.info("batch started", extra={"batch_id": batch.id, "variants": len(variants),
                                          "to_plan": len(todo)})  # fmt: skip

        def outcome(variant: Variant, result: Outcome) -> None:
            nonlocal nominal
            row, plan = result
            self.store.add_batch_row(batch.id, variant.index, row)
            if plan is not None:
                nominal = plan
                self.store.update_batch(batch.id, nominal_plan=plan)
            state["done"] += 1
            state["failed"] += not row.get("succeeded")
            now = time.monotonic()
            if now - state["written"] >= PROGRESS_S or state["done"] == len(variants):
                state["written"] = now
                self.store.update_batch(batch.id, progress=self._progress(state, variants))

        def cancelled() -> bool:
            if self._stop.is_set() or batch.id in self._cancel_here:
                return True
            now = time.monotonic()
            if now - state["looked"] >= SCAN_S:  # a cancel asked of another replica
                state["looked"] = now
                current = self.store.get_batch(batch.id)
                return current is None or current.cancel_requested
            return False

        self.store.update_batch(batch.id, progress=self._progress(state, variants))
        try:
            finished = self.runner.run(todo, outcome, cancelled)
        except Exception as exc:  # the executor itself failed: the batch says so
            log.exception("batch failed", extra={"batch_id": batch.id})
            self.store.update_batch(batch.id, status="failed", finished_at=time.time(),
                                    error=f"{type(exc).__name__}: {exc}")  # fmt: skip
            return
        if not finished:
            if self._stop.is_set() and batch.id not in self._cancel_here:
                return  # shutting down: left running, to be taken over and resumed
            self.store.update_batch(
                batch.id, status="cancelled", finished_at=time.time(), error="cancelled",
                progress=self._progress(state, variants),
            )  # fmt: skip
            self._cancel_here.discard(batch.id)
            return
        table, summary = finish_table(self.store.batch_rows(batch.id), nominal, variants)
        self.store.replace_batch_rows(batch.id, table)
        self.store.update_batch(
            batch.id, status="succeeded", finished_at=time.time(), summary=summary,
            progress=self._progress(state, variants),
        )  # fmt: skip
        log.info("batch done", extra={"batch_id": batch.id, "variants": len(variants)})

    @staticmethod
    def _progress(state: dict[str, Any], variants: list[Variant]) -> dict[str, Any]:
        return {"done": state["done"], "total": len(variants), "failed": state["failed"]}
