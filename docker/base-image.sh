#!/usr/bin/env bash
# Builds local stand-ins for the official base images, for an engine that
# cannot pull from a registry: Debian bookworm by debootstrap (docker import),
# Python 3.11 from Debian's packages on it, and Rust from this machine's own
# toolchain on it. Images already present are kept, so a second call returns
# at once. Prints the build arguments that select them:
#   docker/base-image.sh        ->  PYTHON_IMAGE=... RUST_IMAGE=... RUNTIME_IMAGE=...
set -euo pipefail
debian=local/debian:bookworm-slim
python=local/python:3.11-slim-bookworm
rust=local/rust:1-bookworm

have() { docker image inspect "$1" >/dev/null 2>&1; }
say() { echo "base-image: $*" >&2; }

if ! have "$debian"; then
    if ! command -v debootstrap >/dev/null; then
        say "installing debootstrap"
        sudo=""
        [ "$(id -u)" -eq 0 ] || sudo="sudo"
        $sudo apt-get install -y -q debootstrap >/dev/null \
            || { say "debootstrap is missing and could not be installed"; exit 1; }
    fi
    root=$(mktemp -d)
    trap 'rm -rf "$root"' EXIT
    say "debootstrap bookworm (a minute or two)"
    debootstrap --variant=minbase --include=ca-certificates bookworm "$root" \
        "${DEBIAN_MIRROR:-http://deb.debian.org/debian}" >/dev/null
    rm -rf "$root"/var/lib/apt/lists/* "$root"/var/cache/apt/*.bin
    tar -C "$root" -c . | docker import \
        --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
        --change 'ENV LANG=C.UTF-8' \
        --change 'CMD ["bash"]' - "$debian" >/dev/null
    rm -rf "$root"
    trap - EXIT
fi

if ! have "$python"; then
    say "$python from Debian's python3"
    docker build -q -t "$python" - >/dev/null <<DOCKERFILE
FROM $debian
RUN apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
        python3 python3-venv python3-pip && rm -rf /var/lib/apt/lists/*
CMD ["python3"]
DOCKERFILE
fi

if ! have "$rust"; then
    sysroot=$(rustc --print sysroot)
    say "$rust from this machine's toolchain ($(rustc --version))"
    ctx=$(mktemp -d)
    trap 'rm -rf "$ctx"' EXIT
    cat > "$ctx/Dockerfile" <<DOCKERFILE
FROM $debian
RUN apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
        gcc libc6-dev pkg-config && rm -rf /var/lib/apt/lists/*
COPY toolchain /usr/local/rust
ENV CARGO_HOME=/usr/local/cargo PATH=/usr/local/rust/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
DOCKERFILE
    mkdir "$ctx/toolchain"
    # The compiler, cargo and the standard library; not the docs or sources.
    tar -C "$sysroot" -c --exclude lib/rustlib/src --exclude lib/rustlib/rustc-src bin lib \
        | tar -C "$ctx/toolchain" -x
    docker build -q -t "$rust" "$ctx" >/dev/null
    rm -rf "$ctx"
    trap - EXIT
fi

echo "PYTHON_IMAGE=$python RUST_IMAGE=$rust RUNTIME_IMAGE=$debian"
