# The SLAM server with a named volume for maps, jobs and checkpoints, and one for the numba cache.
#   SLAM_OPERATOR_TOKENS=... SLAM_VIEWER_TOKENS=... docker compose up --build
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
    volumes:
      - slam-data:/data
      - numba-cache:/var/cache/numba
      - ${SLAM_LOGS_HOST_DIR:-./data/logs}:/logs:ro
    stop_grace_period: 30s

volumes:
  slam-data:
  numba-cache:
