# Publishes each env-server replica's port on the host's loopback (an
# ephemeral port per replica: `docker-compose -f docker/compose.yaml -f
# docker/compose.ports.yaml port --index=N env-server 8000` tells which), for
# an agent or a Python client running on the host:
#   docker-compose -f docker/compose.yaml -f docker/compose.ports.yaml up -d --scale env-server=2 env-server
services:
  env-server:
    ports:
      - "127.0.0.1::8000"
