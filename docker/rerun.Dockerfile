# syntax=docker/dockerfile:1
#
# The central Rerun viewer of a seasim deployment: a gRPC proxy on 0.0.0.0:9876 that the workers
# stream every job to (SEASIM_RERUN_URL=rerun+http://<host>:9876/proxy) and a web viewer on
# 0.0.0.0:9090 that connects to it by default. Build context: this directory (docker/):
#   docker build -f docker/rerun.Dockerfile -t seasim-rerun:0.36.3 docker
#
# The rerun CLI (0.36.3) command it runs, through docker/rerun-web.py:
#   rerun --serve-web --bind 0.0.0.0 --port 9876 --web-viewer-port 9091 --server-memory-limit 1GiB
# Rerun's viewer page connects only to a server named in its `?url=` query, so rerun-web.py fronts
# it on 9090 and redirects the bare page to `/?url=rerun+http://<host>:9876/proxy`.

FROM python:3.11-slim-bookworm

ARG RERUN_VERSION=0.36.3
# --no-deps: only the wheel's self-contained `rerun` binary is used (it links glibc, libgcc and
# libudev, all in the base image), not the Python SDK that needs numpy, pyarrow and pillow.
RUN pip install --no-cache-dir --no-deps "rerun-sdk==${RERUN_VERSION}" \
    && groupadd --system --gid 10001 rerun \
    && useradd --system --uid 10001 --gid rerun --create-home --home-dir /home/rerun \
       --shell /usr/sbin/nologin rerun

COPY --chmod=0755 rerun-web.py /usr/local/bin/rerun-web

ENV RERUN_GRPC_PORT=9876 \
    RERUN_WEB_PORT=9090 \
    RERUN_VIEWER_INTERNAL_PORT=9091 \
    RERUN_SERVER_MEMORY_LIMIT=1GiB \
    PYTHONUNBUFFERED=1

USER 10001:10001
WORKDIR /home/rerun
# The viewer's anonymous usage analytics stay off (written to the rerun user's config).
RUN rerun analytics disable

EXPOSE 9876 9090
HEALTHCHECK --interval=10s --timeout=5s --start-period=15s --retries=3 \
    CMD ["rerun-web", "healthcheck"]
ENTRYPOINT ["rerun-web", "serve"]
