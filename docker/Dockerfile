# syntax=docker/dockerfile:1
#
# seasim-server image. Build context: the repository root (see docker/compose.yaml):
#   docker build -f docker/Dockerfile -t seasim-server:latest .
#
# Dependency caching uses cargo-chef rather than hand-written stub sources. The workspace has five
# members, explicit [[bin]]/[[bench]] targets whose files cargo insists on finding even when it
# builds nothing from them, and its manifests are still changing: a stub layer would have to mirror
# every member and target by hand and silently stop caching (or fail) whenever one is added.
# `cargo chef prepare` derives the same skeleton from the manifests themselves, and `cargo chef
# cook` builds only the dependencies from it, so that layer is rebuilt only when a Cargo.toml or
# Cargo.lock changes, not when a source file does.

ARG RUST_IMAGE=rust:1.95-bookworm
ARG RUNTIME_IMAGE=debian:bookworm-slim

FROM ${RUST_IMAGE} AS chef
ARG CARGO_CHEF_VERSION=0.1.78
WORKDIR /src
RUN cargo install cargo-chef --locked --version "${CARGO_CHEF_VERSION}"

# The recipe: every manifest and the lock file, with the crates' own sources left out.
FROM chef AS planner
COPY . .
RUN cargo chef prepare --recipe-path recipe.json

FROM chef AS builder
ENV CARGO_INCREMENTAL=0 \
    CARGO_TERM_COLOR=never
# The pages' plots lay out their text with fontconfig and FreeType (plotters' ttf feature).
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends libfontconfig1-dev libfreetype-dev \
    && rm -rf /var/lib/apt/lists/*
COPY --from=planner /src/recipe.json recipe.json
# Dependencies only: cached until a manifest or Cargo.lock changes.
RUN cargo chef cook --release --locked -p seasim-server --recipe-path recipe.json
# The real sources (server/migrations is embedded into the binary at compile time).
COPY . .
RUN cargo build --release --locked -p seasim-server \
    && install -m 0755 target/release/seasim-server /usr/local/bin/seasim-server

FROM ${RUNTIME_IMAGE} AS runtime
# The binary links glibc, fontconfig and FreeType (no OpenSSL); the pages' plots need a font
# (DejaVu); ca-certificates is there for a rerun+https:// viewer.
# DL3008 (unpinned apt package): the bookworm-slim tag follows Debian point releases, whose archive
# drops superseded versions, so a pinned package would break the build at the next one.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends ca-certificates libfontconfig1 libfreetype6 fonts-dejavu-core \
    && rm -rf /var/lib/apt/lists/* \
    && groupadd --system --gid 10001 seasim \
    && useradd --system --uid 10001 --gid seasim --home-dir /var/lib/seasim --no-create-home \
       --shell /usr/sbin/nologin seasim \
    && install -d -o seasim -g seasim -m 0750 /var/lib/seasim
COPY --from=builder /usr/local/bin/seasim-server /usr/local/bin/seasim-server
ENV SEASIM_ADDR=0.0.0.0:8080 \
    SEASIM_DATA_DIR=/var/lib/seasim
WORKDIR /var/lib/seasim
USER 10001:10001
EXPOSE 8080
# GETs /healthz on SEASIM_ADDR (0.0.0.0 -> 127.0.0.1): no curl needed in the image.
HEALTHCHECK --interval=10s --timeout=5s --start-period=20s --retries=3 \
    CMD ["seasim-server", "healthcheck"]
ENTRYPOINT ["seasim-server"]
