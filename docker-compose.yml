# The whole system as containers: Redis (artifact store + job broker), the three services
# (each gRPC + REST) and a job worker. Every setting comes from the environment (SQ_*,
# see services/sqgrasp/settings.py). Start: `docker compose up --build`.
# Ports on the host: decomposition REST 8081 / gRPC 50061, grasp 8082 / 50062, model 8083 / 50063.
name: sqgrasp

x-sqgrasp-env: &sqgrasp-env
  SQ_STORE: redis://redis:6379/0
  SQ_REDIS_URL: redis://redis:6379/0
  SQ_HOST: 0.0.0.0
  SQ_LOG_LEVEL: INFO
  # Beyond a closed network, require a bearer token and serve TLS (README, "Security"):
  # SQ_API_TOKEN: ${SQ_API_TOKEN}
  # SQ_TLS_CERT_FILE: /run/secrets/sqgrasp-cert.pem
  # SQ_TLS_KEY_FILE: /run/secrets/sqgrasp-key.pem

x-sqgrasp-service: &sqgrasp-service
  build:
    context: .
    dockerfile: deploy/Dockerfile
  image: sqgrasp:0.1.0
  restart: unless-stopped
  stop_grace_period: 15s
  depends_on:
    redis:
      condition: service_healthy

services:
  redis:
    image: redis:7.4.2-alpine
    command: ["redis-server", "--save", "", "--appendonly", "yes", "--maxmemory-policy", "noeviction"]
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10

  decomposition:
    <<: *sqgrasp-service
    command: ["sqgrasp", "serve", "--service", "decomposition"]
    environment:
      <<: *sqgrasp-env
      SQ_HTTP_PORT: "8081"
      SQ_GRPC_PORT: "50061"
    ports:
      - "8081:8081"
      - "50061:50061"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8081/readyz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 6
      start_period: 20s

  grasp:
    <<: *sqgrasp-service
    command: ["sqgrasp", "serve", "--service", "grasp"]
    environment:
      <<: *sqgrasp-env
      SQ_HTTP_PORT: "8082"
      SQ_GRPC_PORT: "50062"
    ports:
      - "8082:8082"
      - "50062:50062"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8082/readyz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 6
      start_period: 20s

  model:
    <<: *sqgrasp-service
    command: ["sqgrasp", "serve", "--service", "model"]
    environment:
      <<: *sqgrasp-env
      SQ_HTTP_PORT: "8083"
      SQ_GRPC_PORT: "50063"
    ports:
      - "8083:8083"
      - "50063:50063"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8083/readyz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 6
      start_period: 20s

  worker:
    <<: *sqgrasp-service
    command: ["sqgrasp", "worker"]
    environment:
      <<: *sqgrasp-env
    healthcheck:
      # Healthy while this container's RQ worker is registered in Redis.
      test: ["CMD", "python", "-c", "import os, socket, sys, redis, rq; c = redis.Redis.from_url(os.environ['SQ_REDIS_URL']); sys.exit(0 if any(w.hostname == socket.gethostname() for w in rq.Worker.all(connection=c)) else 1)"]
      interval: 10s
      timeout: 5s
      retries: 6
      start_period: 20s

volumes:
  redis-data:
