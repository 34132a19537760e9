# Scaled-out heightcut: API nodes without workers, N worker nodes, Redis queue,
# PostgreSQL job records, a shared artifact volume.
#   docker compose up --scale worker=3
#   docker compose exec api heightcut keys create
services:
  postgres:
    image: postgres:16.6
    environment:
      POSTGRES_PASSWORD: heightcut
      POSTGRES_DB: heightcut
    volumes: [pgdata:/var/lib/postgresql/data]
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U postgres"]
      interval: 5s
  redis:
    image: redis:7.4
    command: ["redis-server", "--appendonly", "yes"]
    volumes: [redisdata:/data]
  api:
    build: .
    command: ["heightcut", "serve", "--no-workers"]
    environment: &env
      HEIGHTCUT_DATABASE_URL: postgresql+psycopg://postgres:heightcut@postgres:5432/heightcut
      HEIGHTCUT_QUEUE_URL: redis://redis:6379/0
      HEIGHTCUT_ARTIFACT_STORE: /shared
      HEIGHTCUT_DATA_DIR: /data
    volumes: [shared:/shared]
    ports: ["8000:8000"]
    depends_on:
      postgres: {condition: service_healthy}
      redis: {condition: service_started}
  worker:
    build: .
    command: ["heightcut", "worker", "--threads", "1"]
    # a worker serves no HTTP: the image's /healthz check does not apply; its liveness
    # is its heartbeat in the database (GET /readyz counts live workers)
    healthcheck: {disable: true}
    environment: *env
    volumes: [shared:/shared]
    depends_on:
      postgres: {condition: service_healthy}
      redis: {condition: service_started}
volumes:
  pgdata: {}
  redisdata: {}
  shared: {}
