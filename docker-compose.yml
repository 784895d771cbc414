# The SLAM server with a named volume for maps, jobs and checkpoints, and one for the numba cache.
#   SLAM_OPERATOR_TOKENS=... SLAM_VIEWER_TOKENS=... docker compose up --build
# With the index in Postgres instead of SQLite (docs/deployment.md):
#   SLAM_POSTGRES_PASSWORD=... SLAM_DATABASE_URL=postgresql://slam:...@postgres:5432/slam \
#   SLAM_OPERATOR_TOKENS=... docker compose --profile postgres up --build
services:
  slam:
    build:
      context: .
      dockerfile: ops/Dockerfile
    image: wardslam:latest
    restart: unless-stopped
    ports:
      - "127.0.0.1:8000:8000"
      - "127.0.0.1:8081:8081"
    environment:
      SLAM_OPERATOR_TOKENS: ${SLAM_OPERATOR_TOKENS:?set SLAM_OPERATOR_TOKENS}
      SLAM_VIEWER_TOKENS: ${SLAM_VIEWER_TOKENS:-}
      SLAM_ROBOT_TOKENS: ${SLAM_ROBOT_TOKENS:-}
      SLAM_LOGS_DIR: /logs
      SLAM_DATABASE_URL: ${SLAM_DATABASE_URL:-}  # blank: the embedded SQLite index
    volumes:
      - slam-data:/data
      - numba-cache:/var/cache/numba
      - ${SLAM_LOGS_HOST_DIR:-./data/logs}:/logs:ro
    depends_on:
      postgres:
        condition: service_healthy
        required: false  # only with --profile postgres
    stop_grace_period: 30s

  postgres:
    image: postgres:15-bookworm
    profiles: ["postgres"]
    restart: unless-stopped
    environment:
      POSTGRES_USER: slam
      POSTGRES_PASSWORD: ${SLAM_POSTGRES_PASSWORD:-}
      POSTGRES_DB: slam
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "slam", "-d", "slam"]
      interval: 5s
      retries: 12

volumes:
  slam-data:
  numba-cache:
  postgres-data:
