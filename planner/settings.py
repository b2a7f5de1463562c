"""What the planner reads from its environment, through pydantic-settings (``LOWOBS_`` prefix).

The service's :class:`service.settings.Settings` extends this class, so one settings object
holds everything lowobs reads from the environment; the planner, which must not import the
service, reads only its own part.
"""

from __future__ import annotations

import os
from pathlib import Path

from pydantic import AliasChoices, Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class PlannerSettings(BaseSettings):
    """How leg NLPs are built (README: Speed).

    Attributes
    ----------
    nlp_compile
        ``auto``: compile each NLP shape to C when a compiler is found (``LOWOBS_NLP_COMPILE``);
        ``off``: always evaluate in CasADi's virtual machine.
    nlp_cache
        Directory of the compiled libraries (``LOWOBS_NLP_CACHE``; default
        ``$XDG_CACHE_HOME/lowobs/nlp``, else ``~/.cache/lowobs/nlp``).
    cc
        The C compiler (``CC``, default ``cc``).
    solver_processes
        Worker processes that solve compiled NLPs where the service or ``lowobs fly`` runs
        (``LOWOBS_SOLVER_PROCESSES``; default the number of CPUs; 0: every solve in its
        caller's thread); :mod:`planner.leg.solver_processes`.
    """

    model_config = SettingsConfigDict(env_prefix="LOWOBS_", extra="ignore", populate_by_name=True)

    nlp_compile: str = "auto"
    nlp_cache: Path | None = None
    xdg_cache_home: Path | None = Field(
        default=None, validation_alias=AliasChoices("XDG_CACHE_HOME")
    )
    cc: str = Field(default="cc", validation_alias=AliasChoices("CC"))
    solver_processes: int = Field(default_factory=lambda: os.cpu_count() or 1, ge=0, le=256)

    @field_validator("nlp_compile")
    @classmethod
    def _compile_mode(cls, value: str) -> str:
        if value not in ("auto", "off"):
            raise ValueError(f"LOWOBS_NLP_COMPILE: got {value!r}, expected 'auto' or 'off'")
        return value

    @property
    def nlp_cache_dir(self) -> Path:
        """Where compiled libraries live."""
        if self.nlp_cache is not None:
            return self.nlp_cache
        return (self.xdg_cache_home or Path.home() / ".cache") / "lowobs" / "nlp"
