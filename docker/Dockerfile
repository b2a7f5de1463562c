# lowobs service image: multi-stage, slim, non-root, no torch, with a HEALTHCHECK.
# The default base is the public Debian image; where no registry is reachable, build one with
# debootstrap and pass it as BASE_IMAGE (docker/smoke.sh does that).
ARG BASE_IMAGE=docker.io/library/python:3.11-slim-bookworm
# Optional extras: "ray,parquet" for the scaled deployment (compose.yaml's scaled profile).
ARG EXTRAS=

FROM ${BASE_IMAGE} AS build
ARG EXTRAS
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1 LOWOBS_NLP_CACHE=/opt/lowobs/nlp-cache
WORKDIR /src
# The sources in one layer (.dockerignore lets in pyproject.toml, README.md and the three
# packages), and one RUN (on podman's vfs storage each layer is a whole copy of the file system;
# measured, the smoke took 8 min 52 s so, 8 min 53 s with seven build-stage layers).
COPY . .
# The runtime dependencies only (no [dev], no [train]: torch stays out of the image). Then the
# leg NLPs of the built-in scenarios, compiled to C (planner/leg/compiled.py): the image ships
# the libraries and no compiler; a scenario of another shape is solved in CasADi's virtual
# machine (about half as fast), which the service logs. The three plans at once: their shapes
# compile side by side (3 min 21 s one after another here, 2 min 58 s at once, fig9's alone the
# longest).
RUN python3 -m venv /opt/lowobs \
 && /opt/lowobs/bin/pip install -q --upgrade pip \
 && /opt/lowobs/bin/pip install -q ".${EXTRAS:+[$EXTRAS]}" \
 && /opt/lowobs/bin/python -c "import casadi, planner.guidance, service.api.app" \
 && ! /opt/lowobs/bin/python -c "import torch" 2>/dev/null \
 && apt-get update -q >/dev/null \
 && apt-get install -y -q --no-install-recommends gcc libc6-dev >/dev/null \
 && pids= && for s in fig7 fig8 fig9; do /opt/lowobs/bin/lowobs plan "$s" >/dev/null 2>&1 & pids="$pids $!"; done \
 && for p in $pids; do wait "$p" || exit 1; done \
 && ls /opt/lowobs/nlp-cache/*.so

FROM ${BASE_IMAGE}
# The user first, on the small base; the environment last, in one layer.
RUN (getent group lowobs >/dev/null || groupadd --system lowobs) \
 && (id lowobs >/dev/null 2>&1 || useradd --system --gid lowobs --home-dir /var/lib/lowobs --create-home lowobs) \
 && mkdir -p /var/lib/lowobs/data && chown -R lowobs:lowobs /var/lib/lowobs
COPY --from=build /opt/lowobs /opt/lowobs
USER lowobs
WORKDIR /var/lib/lowobs
ENV PATH=/opt/lowobs/bin:$PATH \
    LOWOBS_NLP_CACHE=/opt/lowobs/nlp-cache \
    LOWOBS_DATA_DIR=/var/lib/lowobs/data \
    LOWOBS_PORT=8080 \
    PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1
EXPOSE 8080
HEALTHCHECK --interval=10s --timeout=3s --start-period=20s --retries=3 \
  CMD ["python3", "-c", "import os, sys, urllib.request; url = 'http://127.0.0.1:%s/healthz' % os.environ['LOWOBS_PORT']; sys.exit(0 if urllib.request.urlopen(url, timeout=2).status == 200 else 1)"]
# --port defaults to $LOWOBS_PORT, which the HEALTHCHECK reads too.
CMD ["lowobs", "serve", "--host", "0.0.0.0"]
