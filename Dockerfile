# syntax=docker/dockerfile:1
# Multi-stage build of the sved service: a Rust build stage, then a small
# Debian runtime with only the binary, run as an unprivileged user.
#
#   docker build -t sved .
#   docker run --rm -p 8080:8080 sved            # dashboard at http://127.0.0.1:8080/

FROM rust:1-slim-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY src src
COPY benches benches
COPY openapi.yaml ./
RUN cargo build --release --locked --bin sved && strip target/release/sved

FROM debian:bookworm-slim
RUN useradd --system --uid 10001 --no-create-home --shell /usr/sbin/nologin sved
COPY --from=build /src/target/release/sved /usr/local/bin/sved
USER sved
EXPOSE 8080
# Inside the container the server must listen on all interfaces; publish the
# port explicitly (-p 127.0.0.1:8080:8080) to keep it private to the host.
HEALTHCHECK --interval=10s --timeout=3s --start-period=5s --retries=3 \
  CMD ["sved", "probe", "http://127.0.0.1:8080/healthz"]
ENTRYPOINT ["sved"]
CMD ["serve", "--listen", "0.0.0.0:8080"]
