# The service beside a mock vehicle. The vehicle listens on UDP 14550; the service may upload to it
# only because its connection string is on the allowlist.
#
#   docker compose -f docker/compose.yaml up                      # one service, SQLite, local workers
#
# The scaled profile: two API replicas sharing one PostgreSQL, planning on a Ray cluster (a head
# and a worker node), beside the same mock vehicle. Name its services, so that the single
# service above stays down:
#
#   python3 -c 'import secrets; print(secrets.token_hex(32))' > docker/ray_token
#   export LOWOBS_API_TOKEN=... LOWOBS_DB_PASSWORD=...
#   docker compose -f docker/compose.yaml --profile scaled up postgres ray-head ray-worker \
#     api-1 api-2 vehicle
#
# api-1 answers on 127.0.0.1:8081, api-2 on 127.0.0.1:8082; put a load balancer in front (a
# live mission's /events must reach the replica that follows it: its "replica" field says which).
x-scaled-api: &scaled-api
  image: localhost/lowobs-ray:latest
  profiles: [scaled]
  environment:
    LOWOBS_API_TOKEN: ${LOWOBS_API_TOKEN:?set LOWOBS_API_TOKEN}
    LOWOBS_UPLOAD_ALLOWLIST: udpout:vehicle:14550
    LOWOBS_DATABASE_URL: postgresql://lowobs:${LOWOBS_DB_PASSWORD:-}@postgres:5432/lowobs
    LOWOBS_EXECUTOR: ray
    LOWOBS_WORKERS: "2"
    LOWOBS_BATCH_WORKERS: "4"
    RAY_ADDRESS: ray-head:6379
    RAY_AUTH_TOKEN_PATH: /run/secrets/ray_token
  secrets: [ray_token]
  depends_on:
    postgres:
      condition: service_healthy
    ray-head:
      condition: service_started
    vehicle:
      condition: service_started

x-ray-node: &ray-node
  image: localhost/lowobs-ray:latest
  profiles: [scaled]
  environment:
    RAY_AUTH_TOKEN_PATH: /run/secrets/ray_token
    RAY_USAGE_STATS_ENABLED: "0"
  secrets: [ray_token]
  # Ray's object store lives in shared memory.
  shm_size: 2gb

services:
  lowobs:
    image: localhost/lowobs:latest
    build:
      context: ..
      dockerfile: docker/Dockerfile
    environment:
      LOWOBS_API_TOKEN: ${LOWOBS_API_TOKEN:?set LOWOBS_API_TOKEN}
      LOWOBS_UPLOAD_ALLOWLIST: udpout:vehicle:14550
      LOWOBS_WORKERS: "2"
    ports:
      - "127.0.0.1:8080:8080"
    volumes:
      - lowobs-data:/var/lib/lowobs/data
    depends_on:
      - vehicle
  vehicle:
    image: localhost/lowobs:latest
    command: ["lowobs", "mock-vehicle", "--connection", "udpin:0.0.0.0:14550", "--time-scale", "50"]

  postgres:
    image: docker.io/library/postgres:15
    profiles: [scaled]
    environment:
      POSTGRES_USER: lowobs
      POSTGRES_PASSWORD: ${LOWOBS_DB_PASSWORD:-}
      POSTGRES_DB: lowobs
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "lowobs", "-d", "lowobs"]
      interval: 5s
      timeout: 3s
      retries: 10
  ray-head:
    <<: *ray-node
    build:
      context: ..
      dockerfile: docker/Dockerfile
      args:
        EXTRAS: ray,parquet
    command: ["ray", "start", "--head", "--block", "--port=6379", "--num-cpus=2",
              "--include-dashboard=false", "--disable-usage-stats"]
  ray-worker:
    <<: *ray-node
    command: ["ray", "start", "--block", "--address=ray-head:6379", "--num-cpus=2"]
    depends_on:
      - ray-head
  api-1:
    <<: *scaled-api
    ports:
      - "127.0.0.1:8081:8080"
  api-2:
    <<: *scaled-api
    ports:
      - "127.0.0.1:8082:8080"

secrets:
  ray_token:
    file: ./ray_token

volumes:
  lowobs-data:
  postgres-data:
