"""The operator's map: the single page, its static files and its base map (no token needed).

Nothing here is secret: the page asks for the token and sends it only as the Authorization
header of its ``/v1`` calls. Every file is served from the package (the vendored npm packages
included, :mod:`service.web.vendor`), so the page works with no network beyond this service;
its Content-Security-Policy lets it talk to this origin only, plus the operator's own tile
server when one is configured.
"""

from __future__ import annotations

import html
import json
from functools import cache
from pathlib import Path
from urllib.parse import urlsplit

from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse, HTMLResponse

from service.api.deps import SettingsDep
from service.settings import Settings

STATIC_DIR = Path(__file__).resolve().parents[2] / "web" / "static"
PAGE = STATIC_DIR / "index.html"
VENDOR = "/static/vendor"
router = APIRouter(tags=["operator map"])


def content_security_policy(settings: Settings) -> str:
    """Return the page's CSP: this origin, and for images the configured tile server's."""
    tiles = ""
    if settings.map_tiles_url is not None and settings.map_pmtiles_path is None:
        # A {s} subdomain template (a., b., c.) is any subdomain of that host.
        parts = urlsplit(settings.map_tiles_url.replace("{s}", "*"))
        tiles = f" {parts.scheme}://{parts.netloc}"
    return (
        "default-src 'self'; script-src 'self'; object-src 'none'; base-uri 'none'; "
        # Leaflet positions its layers through element styles.
        "style-src 'self' 'unsafe-inline'; "
        f"img-src 'self' data: blob:{tiles}; connect-src 'self'; frame-ancestors 'none'"
    )


def base_map(settings: Settings) -> dict[str, str]:
    """Return how the page draws its base map: the built-in offline one, tiles or a PMTiles."""
    if settings.map_pmtiles_path is not None:
        return {"base": "pmtiles", "url": "/map/tiles.pmtiles",
                "attribution": settings.map_attribution}  # fmt: skip
    if settings.map_tiles_url is not None:
        return {"base": "tiles", "url": settings.map_tiles_url,
                "attribution": settings.map_attribution}  # fmt: skip
    return {
        "base": "natural-earth",
        "url": f"{VENDOR}/world-atlas/land-110m.json",
        "detailed_url": f"{VENDOR}/world-atlas/land-50m.json",
        "borders_url": f"{VENDOR}/world-atlas/countries-50m.json",
        "attribution": "Natural Earth 1:50m (public domain) via world-atlas",
    }


@cache
def _page_template() -> str:
    """Return the page as shipped, read once (it is part of the package)."""
    return PAGE.read_text()


@router.get("/", include_in_schema=False)
def operator_map(settings: SettingsDep) -> HTMLResponse:
    """Serve the operator's map page, with its base map's settings in it."""
    config = base_map(settings)
    page = _page_template().replace(
        "<!--base-map-->",
        f'<meta name="lowobs-base-map" content="{html.escape(json.dumps(config))}">',
    )
    headers = {
        "Content-Security-Policy": content_security_policy(settings),
        "Cache-Control": "no-cache",
        "Referrer-Policy": "no-referrer",
        "X-Content-Type-Options": "nosniff",
    }
    if config["base"] == "natural-earth":
        # Fetched while the scripts load, not after them: about 400 ms sooner to the first paint.
        headers["Link"] = ", ".join(
            f"<{config[key]}>; rel=preload; as=fetch; crossorigin=anonymous"
            for key in ("url", "detailed_url", "borders_url")
        )
    return HTMLResponse(page, headers=headers)


@router.get("/map/tiles.pmtiles", include_in_schema=False)
def pmtiles_archive(settings: SettingsDep) -> FileResponse:
    """Serve the operator's tile archive (the page reads it by HTTP range requests)."""
    if settings.map_pmtiles_path is None:
        raise HTTPException(404, "map_pmtiles_path: not set, so there is no tile archive")
    return FileResponse(settings.map_pmtiles_path, media_type="application/octet-stream")
