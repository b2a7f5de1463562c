"""The container deployment as written: docker/compose.yaml and the image's build arguments.

No engine runs compose here (docker/smoke.sh runs the image with podman); these checks keep the
file in step with the code: every LOWOBS_ variable it sets is a setting, the scaled profile's
replicas share one database and one Ray cluster whose address is the head's, and the extras the
image is built with exist.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import yaml

from service.settings import Settings

ROOT = Path(__file__).resolve().parents[1]


def _compose() -> dict[str, Any]:
    document: dict[str, Any] = yaml.safe_load((ROOT / "docker/compose.yaml").read_text())
    return document


def test_every_lowobs_variable_compose_sets_is_a_setting() -> None:
    fields = set(Settings.model_fields)
    for name, service in _compose()["services"].items():
        for variable in service.get("environment", {}):
            if variable.startswith("LOWOBS_"):
                assert variable.removeprefix("LOWOBS_").lower() in fields, (name, variable)


def test_the_scaled_profile_is_two_replicas_on_one_postgres_and_one_ray_cluster() -> None:
    services = _compose()["services"]
    scaled = {n for n, s in services.items() if "scaled" in s.get("profiles", [])}
    assert scaled == {"postgres", "ray-head", "ray-worker", "api-1", "api-2"}
    assert "profiles" not in services["lowobs"]  # the single service is the default, unchanged
    apis = [services["api-1"]["environment"], services["api-2"]["environment"]]
    assert apis[0] == apis[1]
    assert apis[0]["LOWOBS_EXECUTOR"] == "ray"
    assert apis[0]["LOWOBS_DATABASE_URL"].startswith("postgresql://lowobs:")
    assert apis[0]["LOWOBS_DATABASE_URL"].endswith("@postgres:5432/lowobs")
    head = services["ray-head"]["command"]
    port = next(a.split("=")[1] for a in head if a.startswith("--port="))
    assert apis[0]["RAY_ADDRESS"] == f"ray-head:{port}"
    assert f"--address=ray-head:{port}" in services["ray-worker"]["command"]
    assert {services["api-1"]["ports"][0], services["api-2"]["ports"][0]} == {
        "127.0.0.1:8081:8080", "127.0.0.1:8082:8080",
    }  # fmt: skip
    for name in ("api-1", "api-2", "ray-head", "ray-worker"):
        assert services[name]["secrets"] == ["ray_token"]
        assert services[name]["image"] == "localhost/lowobs-ray:latest"


def test_the_ray_image_is_built_with_extras_the_package_has() -> None:
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"
    ]
    asked = _compose()["services"]["ray-head"]["build"]["args"]["EXTRAS"].split(",")
    assert set(asked) <= set(extras) and "ray" in asked
    assert "ARG EXTRAS" in (ROOT / "docker/Dockerfile").read_text()
