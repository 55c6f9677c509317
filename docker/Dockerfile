# syntax=docker/dockerfile:1
# telerehab service image: locked install with uv, non-root, `telerehab serve` on 0.0.0.0:8000.
#   docker build -f docker/Dockerfile -t telerehab .          (from the repository root)
#   docker compose -f docker/compose.yml up --build           (app + PostgreSQL 16)
# Research prototype, not for clinical use.

ARG PYTHON_IMAGE=python:3.11-slim-bookworm
ARG UV_VERSION=0.13.14

FROM ghcr.io/astral-sh/uv:${UV_VERSION} AS uv

FROM ${PYTHON_IMAGE} AS build
COPY --from=uv /uv /uvx /bin/
ENV UV_COMPILE_BYTECODE=1 \
    UV_LINK_MODE=copy \
    UV_PYTHON_DOWNLOADS=never \
    UV_PROJECT_ENVIRONMENT=/app/.venv
WORKDIR /src
# 1) third-party dependencies only (cached while pyproject.toml/uv.lock are unchanged)
COPY pyproject.toml uv.lock README.md ./
RUN --mount=type=cache,target=/root/.cache/uv \
    uv sync --frozen --no-dev --no-install-project
# 2) the application itself, installed non-editable into the same environment
COPY models ./models
COPY control ./control
COPY policy ./policy
COPY web ./web
COPY server ./server
RUN --mount=type=cache,target=/root/.cache/uv \
    uv sync --frozen --no-dev --no-editable

FROM ${PYTHON_IMAGE} AS runtime
RUN useradd --system --uid 10001 --user-group --create-home --home-dir /home/telerehab telerehab \
    && mkdir -p /data && chown telerehab:telerehab /data
COPY --from=build /app/.venv /app/.venv
ENV PATH=/app/.venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    TELEREHAB_DATA_DIR=/data \
    TELEREHAB_HOST=0.0.0.0 \
    TELEREHAB_PORT=8000
# TELEREHAB_SECRET_KEY (>= 32 characters) must be provided at run time: the service refuses
# to listen on 0.0.0.0 without it. TELEREHAB_DATABASE_URL selects PostgreSQL; without it the
# SQLite file /data/telerehab.db is used (mount a volume on /data).
VOLUME ["/data"]
USER telerehab
WORKDIR /home/telerehab
EXPOSE 8000
HEALTHCHECK --interval=10s --timeout=5s --start-period=20s --retries=5 \
    CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=4)"]
CMD ["telerehab", "serve", "--host", "0.0.0.0", "--port", "8000"]
