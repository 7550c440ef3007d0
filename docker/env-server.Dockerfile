# The env-server with everything it serves: gymnasium (classic control, Box2D,
# MuJoCo), dm_control and the project's tasks, rendering with Mesa's software
# EGL. Build from the repository root:
#   docker build -f docker/env-server.Dockerfile -t env-server .
# It listens on 0.0.0.0:8000 and needs a token to do so: ENV_SERVER_TOKEN, or
# a file named by ENV_SERVER_TOKEN_FILE (a secret); ENV_SERVER_INSECURE_NO_TOKEN=1
# serves without one, with a warning. Without either it refuses to start.
ARG PYTHON_IMAGE=python:3.11-slim-bookworm
FROM ${PYTHON_IMAGE}

ENV DEBIAN_FRONTEND=noninteractive \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1
# Mesa's EGL for MuJoCo (MUJOCO_GL=egl); libgl1 and libglib2.0-0 for opencv.
RUN apt-get update -q \
    && apt-get install -y -q --no-install-recommends \
        ca-certificates libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 libgl1 libglib2.0-0 \
    && rm -rf /var/lib/apt/lists/*
# Certificates of a TLS-intercepting proxy the build has to trust (none by
# default: docker/extra-ca/README.md).
COPY docker/extra-ca/ /usr/local/share/ca-certificates/extra/
RUN update-ca-certificates >/dev/null
ENV PIP_CERT=/etc/ssl/certs/ca-certificates.crt

RUN python3 -m venv /opt/env-server
ENV PATH=/opt/env-server/bin:$PATH
# The dependencies of both distributions (server and client) first, at the
# lock's versions, so that a change to the code reuses this layer; the client
# distribution itself is installed from its folder below, never from an index.
COPY env-server/requirements.lock env-server/pyproject.toml /tmp/pins/
COPY env-server/client/pyproject.toml /tmp/pins/client/
RUN python3 -m pip install -q --upgrade pip \
    && python3 -c "import re, tomllib; deps = [d for p in ('/tmp/pins', '/tmp/pins/client') for d in tomllib.load(open(p + '/pyproject.toml', 'rb'))['project']['dependencies']]; print('\n'.join(d for d in deps if re.split('[^A-Za-z0-9_.-]', d)[0] != 'env-server-client'))" > /tmp/pins/deps.txt \
    && python3 -m pip install -q -c /tmp/pins/requirements.lock -r /tmp/pins/deps.txt \
    && rm -rf /tmp/pins
COPY env-server/ /src/env-server/
# env_server/openapi.yaml links to the protocol's document; the build copies it in.
COPY protocol/openapi.yaml /src/protocol/openapi.yaml
RUN python3 -m pip install -q --no-deps /src/env-server/client /src/env-server && rm -rf /src

RUN useradd --system --uid 10001 --create-home --home-dir /home/env-server env-server
USER 10001:10001
WORKDIR /home/env-server
ENV MUJOCO_GL=egl \
    PYOPENGL_PLATFORM=egl \
    SDL_VIDEODRIVER=dummy
EXPOSE 8000
# /v1/health needs no token; 127.0.0.1 is always an allowed Host.
HEALTHCHECK --interval=5s --timeout=3s --start-period=30s --retries=3 \
    CMD ["python3", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/v1/health', timeout=2).status != 200)"]
ENTRYPOINT ["python3", "-m", "env_server", "serve", "--host", "0.0.0.0", "--port", "8000"]
