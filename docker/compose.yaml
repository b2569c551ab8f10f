# seasim on one host: PostgreSQL, the HTTP API, simulation workers and a Rerun web viewer.
#
#   cp docker/.env.example docker/.env        # then edit: at least POSTGRES_PASSWORD
#   docker compose -f docker/compose.yaml up -d --build --scale worker=3
#
# API on http://localhost:${SEASIM_PORT:-8080}, viewer on http://localhost:${RERUN_WEB_PORT:-9090}
# (it connects to the gRPC proxy the workers stream to by itself). Workers on other hosts:
# docker/worker.compose.yaml.
#
# The api and worker services keep their flags in `command:` lists and their settings in
# `environment:` maps: tests/compose/test_compose_native.py reads both back from
# `docker compose config` and runs them natively.

name: seasim

x-seasim-build: &seasim-build
  context: ..
  dockerfile: docker/Dockerfile

services:
  postgres:
    image: postgres:16
    restart: unless-stopped
    environment:
      POSTGRES_USER: ${POSTGRES_USER:-seasim}
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-seasim}
      POSTGRES_DB: ${POSTGRES_DB:-seasim}
    volumes:
      - pgdata:/var/lib/postgresql/data
    # Loopback only by default; workers on other hosts need POSTGRES_BIND=0.0.0.0 (and a real
    # password).
    ports:
      - "${POSTGRES_BIND:-127.0.0.1}:${POSTGRES_PORT:-5432}:5432"
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U \"$${POSTGRES_USER}\" -d \"$${POSTGRES_DB}\""]
      interval: 5s
      timeout: 5s
      retries: 10
      start_period: 10s

  api:
    build: *seasim-build
    image: ${SEASIM_IMAGE:-seasim-server:latest}
    restart: unless-stopped
    command: ["--role", "api"]
    environment:
      DATABASE_URL: postgres://${POSTGRES_USER:-seasim}:${POSTGRES_PASSWORD:-seasim}@postgres:5432/${POSTGRES_DB:-seasim}
      SEASIM_ADDR: 0.0.0.0:8080
      SEASIM_DATA_DIR: /var/lib/seasim
      # Bearer token on /v1: taken from the environment or docker/.env if set there, else open.
      SEASIM_TOKEN:
      RUST_LOG: ${RUST_LOG:-info,tower_http=warn,sqlx=warn}
    ports:
      - "${SEASIM_PORT:-8080}:8080"
    depends_on:
      postgres:
        condition: service_healthy

  # Scale with `--scale worker=N`: no container_name, no host ports.
  worker:
    build: *seasim-build
    image: ${SEASIM_IMAGE:-seasim-server:latest}
    restart: unless-stopped
    command: ["--role", "worker"]
    environment:
      DATABASE_URL: postgres://${POSTGRES_USER:-seasim}:${POSTGRES_PASSWORD:-seasim}@postgres:5432/${POSTGRES_DB:-seasim}
      SEASIM_ADDR: 0.0.0.0:8080
      SEASIM_DATA_DIR: /var/lib/seasim
      SEASIM_RERUN_URL: rerun+http://rerun:9876/proxy
      SEASIM_LEASE_S: ${SEASIM_LEASE_S:-20}
      # Simulation threads per worker: taken from the environment or docker/.env if set there,
      # else one per core.
      SEASIM_WORKERS:
      RUST_LOG: ${RUST_LOG:-info,tower_http=warn,sqlx=warn}
    stop_grace_period: 30s
    depends_on:
      postgres:
        condition: service_healthy
      rerun:
        condition: service_started

  rerun:
    build:
      context: .
      dockerfile: rerun.Dockerfile
    image: ${RERUN_IMAGE:-seasim-rerun:0.36.3}
    restart: unless-stopped
    environment:
      # The host port the browser reaches the gRPC proxy on, for the viewer's default connection.
      RERUN_PUBLIC_GRPC_PORT: ${RERUN_GRPC_PORT:-9876}
      RERUN_SERVER_MEMORY_LIMIT: ${RERUN_SERVER_MEMORY_LIMIT:-1GiB}
    ports:
      - "${RERUN_WEB_PORT:-9090}:9090"
      - "${RERUN_GRPC_PORT:-9876}:9876"

volumes:
  pgdata:
