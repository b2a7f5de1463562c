"""The operator map's files and routes, without a browser: vendored files, CSP, base maps."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from pydantic import ValidationError

from service.api.app import create_app
from service.settings import Settings
from service.web.vendor import MANIFEST, PACKAGES, VENDOR_DIR, sha256
from tests.conftest import TOKEN, InProcessClient


def test_every_vendored_file_is_the_one_the_manifest_recorded() -> None:
    manifest = json.loads(MANIFEST.read_text())
    lock = json.loads((VENDOR_DIR.parents[1] / "npm" / "package-lock.json").read_text())
    recorded = {p["name"]: p for p in manifest["packages"]}
    assert set(recorded) == {p.package for p in PACKAGES}
    for name, package in recorded.items():
        # The version copied is the one the lock pins, and the licence is recorded.
        assert lock["packages"][f"node_modules/{name}"]["version"] == package["version"]
        assert package["license"], name
        if package["license_text"] is not None:
            assert (VENDOR_DIR / package["license_text"]).stat().st_size > 100
        for relative, digest in package["files"].items():
            assert sha256(VENDOR_DIR / relative) == digest, relative


def _client(tmp_path: Path, **settings: object) -> InProcessClient:
    base = {"api_token": TOKEN, "data_dir": tmp_path, "workers": 1}
    return InProcessClient(create_app(Settings.model_validate({**base, **settings})))


def test_the_page_needs_no_token_and_allows_this_origin_only(tmp_path: Path) -> None:
    with _client(tmp_path) as client:
        page = client.request("GET", "/", headers={"Authorization": ""})
        assert page.status_code == 200 and "<title>lowobs" in page.text
        csp = page.headers["content-security-policy"]
        assert "default-src 'self'" in csp and "script-src 'self'" in csp
        assert "connect-src 'self'" in csp and "http" not in csp
        config = page.text.split('name="lowobs-base-map" content="')[1].split('"')[0]
        assert "natural-earth" in config and TOKEN not in page.text
        assert "land-110m.json" in page.headers["link"]
        js = client.request("GET", "/static/js/api.js", headers={"Authorization": ""})
        assert js.status_code == 200 and "Authorization" in js.text
        # The API still asks for its token.
        assert (
            client.request("GET", "/v1/scenarios", headers={"Authorization": ""}).status_code == 401
        )


def test_a_tile_server_base_map_is_allowed_for_images_only(tmp_path: Path) -> None:
    url = "http://127.0.0.1:8081/tiles/{z}/{x}/{y}.png"
    with _client(tmp_path, map_tiles_url=url, map_attribution="local") as client:
        page = client.request("GET", "/")
        csp = page.headers["content-security-policy"]
        assert "img-src 'self' data: blob: http://127.0.0.1:8081" in csp
        assert "connect-src 'self';" in csp and "link" not in page.headers
        assert "&quot;base&quot;: &quot;tiles&quot;" in page.text


def test_a_pmtiles_archive_is_served_by_range_requests(tmp_path: Path) -> None:
    archive = tmp_path / "base.pmtiles"
    archive.write_bytes(bytes(range(256)) * 4)
    with _client(tmp_path, map_pmtiles_path=archive) as client:
        assert "&quot;base&quot;: &quot;pmtiles&quot;" in client.request("GET", "/").text
        part = client.request("GET", "/map/tiles.pmtiles", headers={"Range": "bytes=16-31"})
        assert part.status_code == 206 and part.content == bytes(range(16, 32))


@pytest.mark.parametrize(
    ("field", "value", "expected"),
    [
        ("map_tiles_url", "http://127.0.0.1:8081/tiles.png", "{z}"),
        ("map_pmtiles_path", "/nonexistent/base.pmtiles", "existing .pmtiles file"),
    ],
)
def test_a_bad_base_map_setting_names_its_field(field: str, value: str, expected: str) -> None:
    with pytest.raises(ValidationError, match=field) as error:
        Settings.model_validate({field: value})
    assert expected in str(error.value)
