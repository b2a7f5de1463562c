"""Service settings from the environment (``LOWOBS_`` prefix), through pydantic-settings."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from service.mavlink_link import check_connection_string


class Settings(BaseSettings):
    """Everything the service reads from its environment.

    Attributes
    ----------
    api_token
        Bearer token that creating jobs and uploading need (``LOWOBS_API_TOKEN``). Without one,
        every mutating endpoint answers 401: the service never runs open.
    upload_allowlist
        pymavlink connection strings an upload may target (``LOWOBS_UPLOAD_ALLOWLIST``,
        comma-separated); anything else is refused with 403 before any socket is opened.
    data_dir
        Holds the SQLite database (``LOWOBS_DATA_DIR``).
    workers
        Planning worker processes.
    queue_size
        Jobs that may wait for a worker; beyond it POST answers 429 with Retry-After.
    job_time_limit_s
        Wall-time limit of one planning job.
    max_request_bytes
        Largest request body accepted (413 beyond).
    cors_origins
        Origins allowed by CORS (comma-separated); empty: CORS off.
    """

    model_config = SettingsConfigDict(env_prefix="LOWOBS_", extra="ignore")

    api_token: SecretStr | None = None
    upload_allowlist: Annotated[list[str], NoDecode] = Field(default_factory=list)
    data_dir: Path = Path("data")
    workers: Annotated[int, Field(ge=1, le=64)] = 2
    queue_size: Annotated[int, Field(ge=0, le=10_000)] = 64
    job_time_limit_s: Annotated[float, Field(gt=0)] = 600.0
    max_request_bytes: Annotated[int, Field(ge=1024)] = 1_048_576
    cors_origins: Annotated[list[str], NoDecode] = Field(default_factory=list)
    upload_heartbeat_timeout_s: Annotated[float, Field(gt=0)] = 10.0
    log_level: str = "INFO"

    @field_validator("upload_allowlist", "cors_origins", mode="before")
    @classmethod
    def _split(cls, value: object) -> object:
        if isinstance(value, str):
            return [part.strip() for part in value.split(",") if part.strip()]
        return value

    @field_validator("upload_allowlist")
    @classmethod
    def _connections(cls, value: list[str]) -> list[str]:
        for entry in value:
            check_connection_string(entry)
        return value

    @property
    def database_path(self) -> Path:
        """The SQLite file."""
        return self.data_dir / "lowobs.sqlite3"
