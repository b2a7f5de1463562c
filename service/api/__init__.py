"""The HTTP API: the app factory, dependencies, schemas, observability, a router per resource."""
