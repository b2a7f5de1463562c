#!/usr/bin/env bash
# Build the lowobs image with podman, run the service beside a mock vehicle (two containers),
# plan fig7 and upload it through the API. Follows the podman recipe of docs/facts.md (no registry:
# a Debian base made with debootstrap; vfs storage; runc; host network).
# Usage: bash docker/smoke.sh   (root; installs podman, runc and debootstrap with apt if missing)
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v podman >/dev/null || ! command -v debootstrap >/dev/null; then
  apt-get install -y -q podman runc debootstrap >/dev/null \
    || { apt-get update -q >/dev/null && apt-get install -y -q podman runc debootstrap >/dev/null; }
fi
state=${LOWOBS_SMOKE_DIR:-/tmp/lowobs-smoke}
mkdir -p "$state"
export CONTAINERS_CONF="$state/containers.conf"
printf '[containers]\ndefault_ulimits = []\n[engine]\ncgroup_manager = "cgroupfs"\n' > "$CONTAINERS_CONF"
P=(podman --storage-driver=vfs)
if ! "${P[@]}" image exists localhost/deb-base:bookworm; then
  rm -rf "$state/rootfs"
  debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates bookworm \
    "$state/rootfs" >/dev/null
  tar -C "$state/rootfs" -c . | "${P[@]}" import - localhost/deb-base:bookworm >/dev/null
fi
# docker format: the OCI format has no HEALTHCHECK. --layers=false: one commit per stage, not one
# per instruction (on vfs each commit copies the whole file system).
"${P[@]}" build -q --layers=false --format docker --build-arg BASE_IMAGE=localhost/deb-base:bookworm \
  -v /etc/ssl/certs:/etc/ssl/certs:ro --network=host -t localhost/lowobs:latest -f docker/Dockerfile .
size=$("${P[@]}" image inspect localhost/lowobs:latest --format '{{.Size}}')

free_port() { python3 -c 'import socket; s=socket.socket(socket.AF_INET, socket.SOCK_'"$1"'); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
vport=$(free_port DGRAM); aport=$(free_port STREAM)
token=$(python3 -c 'import secrets; print(secrets.token_hex(16))')
cleanup() {
  "${P[@]}" rm -f -t 2 lowobs-smoke-api lowobs-smoke-vehicle >/dev/null 2>&1 || true
  "${P[@]}" image prune -f >/dev/null 2>&1 || true  # vfs keeps every old build in full
}
trap cleanup EXIT
cleanup
# No systemd here to run health checks on a timer: they are run by hand below.
"${P[@]}" run -d --runtime runc --network=host --name lowobs-smoke-vehicle --health-interval=disable \
  localhost/lowobs:latest \
  lowobs mock-vehicle --connection "udpin:127.0.0.1:$vport" --time-scale 200 >/dev/null
"${P[@]}" run -d --runtime runc --network=host --name lowobs-smoke-api --health-interval=disable \
  -e LOWOBS_API_TOKEN="$token" -e LOWOBS_UPLOAD_ALLOWLIST="udpout:127.0.0.1:$vport" \
  -e LOWOBS_PORT="$aport" localhost/lowobs:latest lowobs serve --host 127.0.0.1 >/dev/null
for _ in $(seq 120); do
  if python3 -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:$aport/readyz', timeout=1)" 2>/dev/null; then break; fi
  sleep 0.5
done
# Measured in the service's own container: each container started on vfs copies the image.
venv=$("${P[@]}" exec lowobs-smoke-api du -sm /opt/lowobs | cut -f1)
echo "image localhost/lowobs:latest: $((size / 1000000)) MB (the virtual environment: $venv MB)"
uid=$("${P[@]}" exec lowobs-smoke-api id -u)
[ "$uid" != 0 ] || { echo "the service runs as root" >&2; exit 1; }
if "${P[@]}" exec lowobs-smoke-api python3 -c 'import torch' 2>/dev/null; then
  echo "torch is in the image" >&2; exit 1
fi
"${P[@]}" healthcheck run lowobs-smoke-api
# The built-in scenarios' NLPs were compiled in the build stage; the image has no compiler.
"${P[@]}" exec lowobs-smoke-api python3 -c '
import shutil
from planner.scenario import load_scenario
from planner.leg.problem import LegShape
from planner.leg.transcription import LegTranscription
s = load_scenario("fig7")
status = LegTranscription(LegShape.of(2, s.solver, s.guidance, s.objective)).compiled.status
assert status == "cached" and shutil.which("cc") is None, status
print("fig7 NLP: compiled library from the image")'
echo "HEALTHCHECK: healthy; runs as uid $uid; no torch"
python3 docker/smoke_client.py "http://127.0.0.1:$aport" "$token" "udpout:127.0.0.1:$vport"
