# Extra simulation workers on another host, sharing the central deployment's queue (its
# PostgreSQL) and streaming to its Rerun viewer. Run on the extra host, from a checkout of the
# repository (to build the image) or with SEASIM_IMAGE naming an image pushed from the central one:
#
#   DATABASE_URL=postgres://seasim:PASSWORD@central-host:5432/seasim \
#   SEASIM_RERUN_URL=rerun+http://central-host:9876/proxy \
#   docker compose -f docker/worker.compose.yaml up -d --scale worker=2
#
# The central PostgreSQL must be published beyond loopback (POSTGRES_BIND in its docker/.env).

name: seasim-worker

services:
  worker:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: ${SEASIM_IMAGE:-seasim-server:latest}
    restart: unless-stopped
    command: ["--role", "worker"]
    environment:
      DATABASE_URL: ${DATABASE_URL:?set DATABASE_URL to the central postgres}
      SEASIM_ADDR: 0.0.0.0:8080
      SEASIM_DATA_DIR: /var/lib/seasim
      # The central viewer's gRPC proxy; unset: no live streaming from this host.
      SEASIM_RERUN_URL:
      SEASIM_LEASE_S: ${SEASIM_LEASE_S:-20}
      # Simulation threads per worker container; unset: one per core.
      SEASIM_WORKERS:
      RUST_LOG: ${RUST_LOG:-info,tower_http=warn,sqlx=warn}
    stop_grace_period: 30s
