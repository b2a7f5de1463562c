"""One router per resource: plans, missions, uploads, scenarios, operations."""
