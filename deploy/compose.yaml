# Two waymarkd replicas on one PostgreSQL 15, with a one-shot key bootstrap.
#   export WAYMARK_DB_PASSWORD=...            # required; never stored here
#   scripts/image.sh waymark:dev              # the image, from build/
#   podman-compose -f deploy/compose.yaml up -d   (or docker compose)
#   podman-compose -f deploy/compose.yaml run --rm keys cat /var/lib/waymark/admin-key.json
# The replicas listen on 127.0.0.1:50051 and 127.0.0.1:50052; put a gRPC
# load balancer (or the client's address list) in front of both.
name: waymark

x-waymarkd: &waymarkd
  image: ${WAYMARK_IMAGE:-localhost/waymark:dev}
  restart: unless-stopped
  command: ["--grpc", "0.0.0.0:50051", "--store", "postgresql://waymark@postgres:5432/waymark",
            "--drain-seconds", "10"]
  environment:
    PGPASSWORD: ${WAYMARK_DB_PASSWORD:?set WAYMARK_DB_PASSWORD}
  depends_on:
    postgres:
      condition: service_healthy
    keys:
      condition: service_completed_successfully
  # SIGTERM drains (health NOT_SERVING, in-flight calls finish); give it time.
  stop_grace_period: 20s
  ulimits:
    nofile: {soft: 1024, hard: 1024}
    nproc: {soft: 4096, hard: 4096}
  healthcheck:
    test: ["CMD", "waymarkd", "--health-check", "127.0.0.1:50051", "--service", "waymark.v1.MapService"]
    interval: 10s
    timeout: 5s
    retries: 3
    start_period: 10s

services:
  postgres:
    image: docker.io/library/postgres:15
    restart: unless-stopped
    environment:
      POSTGRES_USER: waymark
      POSTGRES_DB: waymark
      POSTGRES_PASSWORD: ${WAYMARK_DB_PASSWORD:?set WAYMARK_DB_PASSWORD}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "waymark", "-d", "waymark"]
      interval: 5s
      timeout: 3s
      retries: 20

  # Creates the schema (first open) and one admin key, once: a second `up`
  # finds the key file and does nothing. The key is shown only in that file
  # (mode 0600, on its own volume); the store keeps only its hash.
  keys:
    image: ${WAYMARK_IMAGE:-localhost/waymark:dev}
    entrypoint: ["/bin/bash", "-c"]
    command:
      - >-
        umask 077; test -s /var/lib/waymark/admin-key.json ||
        waymark admin create-key --store postgresql://waymark@postgres:5432/waymark
        --tenant fleet --role admin --json > /var/lib/waymark/admin-key.json
    environment:
      PGPASSWORD: ${WAYMARK_DB_PASSWORD:?set WAYMARK_DB_PASSWORD}
    volumes:
      - keys:/var/lib/waymark
    depends_on:
      postgres:
        condition: service_healthy
    restart: "no"

  waymarkd-1:
    <<: *waymarkd
    ports: ["127.0.0.1:50051:50051"]

  waymarkd-2:
    <<: *waymarkd
    ports: ["127.0.0.1:50052:50051"]

volumes:
  pgdata:
  keys:
