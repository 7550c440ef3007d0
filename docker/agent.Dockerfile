# The agent: cargo builds it in a builder stage, and a slim runtime stage
# holds the binary alone, run as a non-root user. Build from the repository root:
#   docker build -f docker/agent.Dockerfile -t agent .
# It trains and evaluates against env-servers named with --env-url (it has
# no Python, so it cannot start its own).
ARG RUST_IMAGE=rust:1-bookworm
ARG RUNTIME_IMAGE=debian:bookworm-slim

FROM ${RUST_IMAGE} AS builder
# Certificates of a TLS-intercepting proxy cargo has to trust (none by
# default: docker/extra-ca/README.md).
COPY docker/extra-ca/ /usr/local/share/ca-certificates/extra/
RUN update-ca-certificates >/dev/null
ENV CARGO_HTTP_CAINFO=/etc/ssl/certs/ca-certificates.crt \
    CARGO_TERM_PROGRESS_WHEN=never
WORKDIR /src
# The dependency graph first, from the manifests and the lock alone (empty
# sources in their place), so that a change to the project's code reuses
# this layer and compiles only the project's crates below.
COPY Cargo.toml Cargo.lock ./
COPY protocol/Cargo.toml protocol/
COPY env-server-rs/Cargo.toml env-server-rs/
COPY agent/Cargo.toml agent/
COPY tests/Cargo.toml tests/
COPY docker/cargo-stubs.sh /usr/local/bin/
RUN cargo-stubs.sh protocol/Cargo.toml env-server-rs/Cargo.toml agent/Cargo.toml tests/Cargo.toml \
    && cargo build --release --locked -p agent \
    && rm -rf protocol env-server-rs agent tests
COPY protocol protocol
COPY env-server-rs env-server-rs
COPY agent agent
COPY tests tests
# No .git in the context: the commit comes in as a build argument.
ARG AGENT_COMMIT=unknown
ENV AGENT_COMMIT=${AGENT_COMMIT}
# The sources are newer than the stubs' build, whatever times COPY kept.
RUN find protocol env-server-rs agent tests -name '*.rs' -exec touch {} + \
    && cargo build --release --locked -p agent \
    && install -m 0755 target/release/agent /usr/local/bin/agent

FROM ${RUNTIME_IMAGE}
RUN useradd --system --uid 10001 --create-home --home-dir /home/agent agent \
    && mkdir -p /runs && chown agent:agent /runs
COPY --from=builder /usr/local/bin/agent /usr/local/bin/agent
USER 10001:10001
WORKDIR /runs
ENTRYPOINT ["agent"]
CMD ["--help"]
