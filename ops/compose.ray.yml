# Sessions on a Ray cluster (docs/deployment.md, "Sessions on a Ray cluster"): one API server,
# a Ray head, N Ray workers and Postgres, all on one data volume.
#   export SLAM_POSTGRES_PASSWORD=$(openssl rand -hex 16) SLAM_OPERATOR_TOKENS=$(openssl rand -hex 16)
#   docker compose -f ops/compose.ray.yml up --build -d --scale ray-worker=3
# Every container runs the same image (Ray needs one Ray and one Python version in a cluster),
# built with the ray extra. Across machines, /data must be one shared volume (NFS, CephFS, ...)
# mounted at the same path everywhere: the actors write the sessions' checkpoints there.
x-image: &image
  build:
    context: ..
    dockerfile: ops/Dockerfile
    args:
      EXTRAS: "[ray]"
  image: wardslam-ray:latest

x-ray-env: &ray-env
  # The head takes a node for dead after 4 missed health checks 0.5 s apart (Ray's default:
  # 5 x 3 s), so that a session resumes within the 10 s target.
  RAY_health_check_period_ms: "500"
  RAY_health_check_failure_threshold: "4"
  RAY_USAGE_STATS_ENABLED: "0"
  NUMBA_CACHE_DIR: /var/cache/numba

services:
  postgres:
    image: postgres:15-bookworm
    environment:
      POSTGRES_USER: slam
      POSTGRES_PASSWORD: ${SLAM_POSTGRES_PASSWORD:?set SLAM_POSTGRES_PASSWORD}
      POSTGRES_DB: slam
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "slam", "-d", "slam"]
      interval: 5s
      retries: 12

  ray-head:
    <<: *image
    # No CPUs for actors on the head: it schedules; the workers hold the sessions.
    command: ["ray", "start", "--head", "--port", "6379", "--num-cpus", "0", "--block",
              "--include-dashboard", "false", "--disable-usage-stats"]
    environment: *ray-env
    shm_size: 1gb
    volumes:
      - slam-data:/data
      - numba-cache:/var/cache/numba

  ray-worker:
    <<: *image
    # 2 CPUs each: at SLAM_RAY_SESSION_CPUS 0.5, four robots per worker.
    command: ["ray", "start", "--address", "ray-head:6379", "--num-cpus", "2", "--block",
              "--disable-usage-stats"]
    environment: *ray-env
    deploy:
      replicas: 2
    shm_size: 1gb
    depends_on: [ray-head]
    volumes:
      - slam-data:/data
      - numba-cache:/var/cache/numba

  slam:
    <<: *image
    restart: unless-stopped
    ports:
      - "127.0.0.1:8000:8000"
    environment:
      <<: *ray-env
      SLAM_OPERATOR_TOKENS: ${SLAM_OPERATOR_TOKENS:?set SLAM_OPERATOR_TOKENS}
      SLAM_VIEWER_TOKENS: ${SLAM_VIEWER_TOKENS:-}
      SLAM_ROBOT_TOKENS: ${SLAM_ROBOT_TOKENS:-}
      SLAM_DATABASE_URL: postgresql://slam:${SLAM_POSTGRES_PASSWORD}@postgres:5432/slam
      SLAM_SERVER_ID: slam-1
      SLAM_BACKEND: ray
      SLAM_RAY_ADDRESS: ray-head:6379
      SLAM_RAY_SESSION_CPUS: "0.5"
      SLAM_CHECKPOINT_INTERVAL_S: "5"
      SLAM_VISER_ENABLED: "false"
    depends_on:
      postgres: { condition: service_healthy }
      ray-head: { condition: service_started }
    volumes:
      - slam-data:/data
      - numba-cache:/var/cache/numba
    stop_grace_period: 30s

volumes:
  slam-data:
  numba-cache:
  postgres-data:
