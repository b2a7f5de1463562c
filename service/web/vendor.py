"""Vendor the operator map's front-end packages: pinned npm versions copied in as static files.

``python -m service.web.vendor`` installs ``service/web/npm/package-lock.json`` with ``npm ci``
(versions and integrity hashes pinned there, no install scripts run) into a temporary folder,
copies the files the page loads into ``service/web/static/vendor/``, and writes
``vendor/MANIFEST.json``: each package's name, version and licence, and each copied file's
SHA-256, with the licence texts beside it. Nothing is built or fetched when lowobs is installed
or run; a test checks the copied files against the manifest.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

WEB = Path(__file__).resolve().parent
NPM_DIR = WEB / "npm"
VENDOR_DIR = WEB / "static" / "vendor"
MANIFEST = VENDOR_DIR / "MANIFEST.json"


@dataclass(frozen=True)
class Vendored:
    """One npm package: the files the page loads, and where its licence text is."""

    package: str
    files: tuple[str, ...]
    license_file: str | None
    #: Why the page needs it (written to the manifest).
    purpose: str


PACKAGES: tuple[Vendored, ...] = (
    Vendored(
        "leaflet",
        (
            "dist/leaflet.js",
            "dist/leaflet.css",
            "dist/images/layers.png",
            "dist/images/layers-2x.png",
        ),
        "LICENSE",
        "the web map: SVG/canvas layers, no WebGL needed (headless and tablets render alike)",
    ),
    Vendored(
        "world-atlas",
        ("land-110m.json", "land-50m.json", "countries-50m.json"),
        "LICENSE",
        "the offline base map: Natural Earth land (1:110m first, then 1:50m) and 1:50m borders",
    ),
    Vendored(
        "topojson-client",
        ("dist/topojson-client.min.js",),
        "LICENSE",
        "turns world-atlas's TopoJSON into GeoJSON coastlines and borders",
    ),
    Vendored(
        "geographiclib-geodesic",
        ("geographiclib-geodesic.min.js",),
        "LICENSE.txt",
        "Karney's geodesics: the scenario frame (azimuthal equidistant on WGS84) in the page",
    ),
    Vendored(
        "pmtiles",
        ("dist/pmtiles.js",),
        None,  # the package ships no licence file; its package.json says BSD-3-Clause
        "an operator's offline raster tile archive (.pmtiles) as the base map",
    ),
)


def sha256(path: Path) -> str:
    """Return the hex SHA-256 of a file."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def vendor(npm: str = "npm") -> dict[str, object]:
    """Install the pinned packages and copy them in; return the manifest written."""
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for name in ("package.json", "package-lock.json"):
            shutil.copy2(NPM_DIR / name, work / name)
        subprocess.run(
            [npm, "ci", "--ignore-scripts", "--no-audit", "--no-fund"], cwd=work, check=True
        )
        if VENDOR_DIR.exists():
            shutil.rmtree(VENDOR_DIR)
        (VENDOR_DIR / "licenses").mkdir(parents=True)
        packages = []
        for item in PACKAGES:
            source = work / "node_modules" / item.package
            meta = json.loads((source / "package.json").read_text())
            files = {}
            for relative in item.files:
                # leaflet.css finds its images at images/ beside it: keep the folders below dist/
                target = VENDOR_DIR / item.package / relative.removeprefix("dist/")
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(source / relative, target)
                files[str(target.relative_to(VENDOR_DIR))] = sha256(target)
            license_text = None
            if item.license_file is not None:
                license_text = f"licenses/{item.package}.txt"
                shutil.copy2(source / item.license_file, VENDOR_DIR / license_text)
            packages.append(
                {
                    "name": meta["name"], "version": meta["version"],
                    "license": meta.get("license"), "license_text": license_text,
                    "purpose": item.purpose, "files": files,
                }
            )  # fmt: skip
    manifest: dict[str, object] = {
        "generated_by": "python -m service.web.vendor",
        "lock": "service/web/npm/package-lock.json",
        "packages": packages,
    }
    MANIFEST.write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


def main() -> None:
    """Vendor the packages and print what was copied."""
    manifest = vendor()
    for package in manifest["packages"]:  # type: ignore[attr-defined]
        print(f"{package['name']} {package['version']} ({package['license']}): "
              f"{', '.join(package['files'])}")  # fmt: skip


if __name__ == "__main__":
    main()
