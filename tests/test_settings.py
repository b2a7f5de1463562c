"""One Settings for everything lowobs reads from the environment."""

from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import ValidationError

from planner.settings import PlannerSettings
from service.settings import Settings


def test_the_service_settings_hold_the_planners_and_keep_secrets(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("LOWOBS_SIGNING_PASSPHRASE", "correct horse")
    monkeypatch.setenv("LOWOBS_PORT", "9090")
    monkeypatch.setenv("LOWOBS_NLP_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", "/usr/bin/gcc")
    settings = Settings()
    assert isinstance(settings, PlannerSettings)
    assert (
        settings.port == 9090
        and settings.nlp_cache_dir == tmp_path
        and settings.cc == "/usr/bin/gcc"
    )
    assert settings.signing_passphrase is not None
    assert settings.signing_passphrase.get_secret_value() == "correct horse"
    assert "correct horse" not in repr(settings)


def test_the_cache_defaults_to_the_users_cache(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("LOWOBS_NLP_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", "/var/cache/someone")
    assert PlannerSettings().nlp_cache_dir == Path("/var/cache/someone/lowobs/nlp")


def test_bad_values_name_the_variable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LOWOBS_PORT", "70000")
    with pytest.raises(ValidationError, match="port"):
        Settings()
    monkeypatch.delenv("LOWOBS_PORT")
    monkeypatch.setenv("LOWOBS_UPLOAD_ALLOWLIST", "udpout:127.0.0.1:14550, nonsense")
    with pytest.raises(ValidationError, match="connection: got 'nonsense'"):
        Settings()
