# SLAM server image: slim Python, non-root, numba cache and data on volumes, health check.
#   docker build -f ops/Dockerfile -t wardslam .
#   docker run -p 8000:8000 -e SLAM_OPERATOR_TOKENS=change-me wardslam
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_CACHE_DIR=/var/cache/numba \
    SLAM_HOST=0.0.0.0 \
    SLAM_PORT=8000 \
    SLAM_DATA_DIR=/data \
    SLAM_VISER_PORT=8081

RUN groupadd --system --gid 10001 slam \
    && useradd --system --uid 10001 --gid slam --home-dir /app --shell /usr/sbin/nologin slam

WORKDIR /app
COPY pyproject.toml README.md ./
COPY slamcore ./slamcore
COPY server ./server
COPY web ./web
# EXTRAS="[ray]" adds Ray, for the Ray head, workers and an API server with SLAM_BACKEND=ray.
ARG EXTRAS=""
RUN pip install ".${EXTRAS}" \
    && mkdir -p /data /var/cache/numba \
    && chown -R slam:slam /data /var/cache/numba

USER slam
VOLUME ["/data", "/var/cache/numba"]
EXPOSE 8000 8081

# /readyz is 503 until the numba kernels are compiled (first start: up to a minute).
HEALTHCHECK --interval=15s --timeout=5s --start-period=120s --retries=3 \
    CMD python -c "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/readyz' % os.environ.get('SLAM_PORT', '8000'), timeout=4)" || exit 1

# Binding 0.0.0.0 needs tokens: the server refuses to start open on a non-loopback address.
CMD ["slam", "serve"]
