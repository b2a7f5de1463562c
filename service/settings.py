"""Everything lowobs reads from the environment (``LOWOBS_`` prefix), through pydantic-settings."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, SecretStr, ValidationInfo, field_validator
from pydantic_settings import NoDecode, SettingsConfigDict

from planner.settings import PlannerSettings
from service.mavlink.connection import Connection
from service.mavlink.link import signing_key

#: The shortest bearer token the service accepts.
MIN_TOKEN_CHARS = 16


class Settings(PlannerSettings):
    """Everything lowobs reads from its environment: the planner's part, and the service's.

    Attributes
    ----------
    api_token
        Bearer token of everything under ``/v1`` (``LOWOBS_API_TOKEN``), reads and writes, at
        least 16 characters. Without one every ``/v1`` request answers 401 (reads pass with
        :attr:`read_token`): the service never runs open.
    read_token
        A second bearer token that reads but changes nothing (``LOWOBS_READ_TOKEN``): for a
        display or a log collector. Every ``/v1`` read needs one of the two tokens.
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
    request_body_timeout_s
        A request's whole body must arrive within this (``LOWOBS_REQUEST_BODY_TIMEOUT_S``): 408.
    cors_origins
        Origins allowed by CORS (comma-separated); empty: CORS off.
    upload_heartbeat_timeout_s
        How long an upload waits for the vehicle's heartbeat.
    port
        Port of ``lowobs serve`` (``LOWOBS_PORT``; the container's HEALTHCHECK reads it too).
    signing_passphrase
        MAVLink 2 signing passphrase of every link to a vehicle: the API's uploads and vehicle
        verbs, ``lowobs upload``, ``lowobs mission ...`` and ``lowobs mock-vehicle``
        (``LOWOBS_SIGNING_PASSPHRASE``; a command-line option wins).
    vehicle_signing_passphrases
        A passphrase per vehicle, by connection (``LOWOBS_VEHICLE_SIGNING_PASSPHRASES``, a JSON
        object such as ``{"udpout:10.0.0.2:14550": "..."}``); it wins over
        :attr:`signing_passphrase` for that vehicle. Keys are never part of any answer.
    database_url
        The store (``LOWOBS_DATABASE_URL``): ``postgresql://user:password@host:5432/db`` for a
        PostgreSQL database that several replicas share, ``sqlite:///path`` for a SQLite file
        elsewhere; None: the SQLite file in :attr:`data_dir`. Never part of any answer.
    executor
        Where planning jobs run (``LOWOBS_EXECUTOR``): ``local`` worker processes, or ``ray``,
        long-lived actors on the Ray cluster at ``RAY_ADDRESS`` (``pip install lowobs[ray]``).
        :attr:`workers` is the number of either.
    batch_workers
        Workers planning a batch study's variants (``LOWOBS_BATCH_WORKERS``): local processes
        beside the planning workers, or Ray tasks in flight.
    replica_stale_s
        A replica sharing the store that has not beaten for this long is taken for dead, and its
        running jobs, uploads and live missions are taken over (``LOWOBS_REPLICA_STALE_S``).
    new_store
        Start an empty store although the data directory's marker says one lived there
        (``LOWOBS_NEW_STORE``): without it a deleted or emptied database stops the start-up.
    log_level
        Level of the JSON logs.
    map_tiles_url
        The operator map's base map from a local tile server (``LOWOBS_MAP_TILES_URL``), a
        Leaflet URL template with ``{z}``, ``{x}`` and ``{y}``; None: the built-in offline map
        (Natural Earth coastlines and borders under a graticule).
    map_pmtiles_path
        The base map from an offline raster tile archive (``LOWOBS_MAP_PMTILES_PATH``, a
        ``.pmtiles`` file), served to the page at ``/map/tiles.pmtiles``; wins over
        :attr:`map_tiles_url`.
    map_attribution
        Attribution shown under a tile base map (``LOWOBS_MAP_ATTRIBUTION``).
    """

    model_config = SettingsConfigDict(env_prefix="LOWOBS_", extra="ignore", populate_by_name=True)

    api_token: SecretStr | None = None
    read_token: SecretStr | None = None
    upload_allowlist: Annotated[list[str], NoDecode] = Field(default_factory=list)
    data_dir: Path = Path("data")
    workers: Annotated[int, Field(ge=1, le=64)] = 2
    queue_size: Annotated[int, Field(ge=0, le=10_000)] = 64
    job_time_limit_s: Annotated[float, Field(gt=0)] = 600.0
    max_request_bytes: Annotated[int, Field(ge=1024)] = 1_048_576
    request_body_timeout_s: Annotated[float, Field(gt=0, le=3600)] = 30.0
    cors_origins: Annotated[list[str], NoDecode] = Field(default_factory=list)
    upload_heartbeat_timeout_s: Annotated[float, Field(gt=0)] = 10.0
    port: Annotated[int, Field(ge=1, le=65535)] = 8080
    signing_passphrase: SecretStr | None = None
    vehicle_signing_passphrases: dict[str, SecretStr] = Field(default_factory=dict)
    log_level: str = "INFO"
    database_url: SecretStr | None = None
    executor: Literal["local", "ray"] = "local"
    batch_workers: Annotated[int, Field(ge=1, le=1024)] = 2
    replica_stale_s: Annotated[float, Field(ge=1.0, le=3600.0)] = 15.0
    new_store: bool = False
    map_tiles_url: str | None = None
    map_pmtiles_path: Path | None = None
    map_attribution: Annotated[str, Field(max_length=500)] = ""

    def signing_key(self, connection: str | None = None) -> bytes | None:
        """Return the MAVLink 2 signing key for ``connection`` (None: unsigned).

        The vehicle's own passphrase (:attr:`vehicle_signing_passphrases`, matched in the
        connection's normal form) if it has one, else :attr:`signing_passphrase`.
        """
        passphrase = self.signing_passphrase
        if connection is not None:
            passphrase = self.vehicle_signing_passphrases.get(
                str(Connection.parse(connection)), passphrase
            )
        return signing_key(passphrase.get_secret_value()) if passphrase else None

    @field_validator("vehicle_signing_passphrases")
    @classmethod
    def _vehicles(cls, value: dict[str, SecretStr]) -> dict[str, SecretStr]:
        normal = {str(Connection.parse(connection)): secret for connection, secret in value.items()}
        for connection, secret in normal.items():
            if not secret.get_secret_value():
                raise ValueError(
                    f"vehicle_signing_passphrases[{connection!r}]: got an empty passphrase, "
                    "expected a shared secret"
                )
        return normal

    @field_validator("api_token", "read_token")
    @classmethod
    def _long_enough(cls, value: SecretStr | None, info: ValidationInfo) -> SecretStr | None:
        # A one-character token was taken without a word; 16 is what a guess cannot reach.
        size = len(value.get_secret_value()) if value is not None else MIN_TOKEN_CHARS
        if size < MIN_TOKEN_CHARS:
            raise ValueError(
                f"{info.field_name}: got {size} characters, expected at least "
                f"{MIN_TOKEN_CHARS} (make one: python3 -c 'import secrets; "
                "print(secrets.token_hex(16))')"
            )
        return value

    @field_validator("map_tiles_url")
    @classmethod
    def _tile_template(cls, value: str | None) -> str | None:
        if value is not None and not all(key in value for key in ("{z}", "{x}", "{y}")):
            raise ValueError(
                f"map_tiles_url: got {value!r}, expected a URL template with {{z}}, {{x}} and "
                "{y}, e.g. http://127.0.0.1:8081/tiles/{z}/{x}/{y}.png"
            )
        return value

    @field_validator("map_pmtiles_path")
    @classmethod
    def _pmtiles_file(cls, value: Path | None) -> Path | None:
        if value is not None and (value.suffix != ".pmtiles" or not value.is_file()):
            raise ValueError(
                f"map_pmtiles_path: got {str(value)!r}, expected an existing .pmtiles file"
            )
        return value

    @field_validator("upload_allowlist", "cors_origins", mode="before")
    @classmethod
    def _split(cls, value: object) -> object:
        if isinstance(value, str):
            return [part.strip() for part in value.split(",") if part.strip()]
        return value

    @field_validator("upload_allowlist")
    @classmethod
    def _connections(cls, value: list[str]) -> list[str]:
        # Held in the normal form requests are compared in (a device need not be plugged in yet).
        return [str(Connection.parse(entry)) for entry in value]

    @property
    def database_path(self) -> Path:
        """The SQLite file."""
        return self.data_dir / "lowobs.sqlite3"
