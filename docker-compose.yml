# The full stack, one container per service, all from one image.
# `lfd up` runs the same services as local processes from this file (tools/launcher.py):
# the commands, dependencies, health check and stop grace periods below are the single
# source of truth. Only the network variables (LFD_ROUTER, LFD_ROUTER_LISTEN) differ
# locally, where everything binds to loopback. LFD_LOGS (default ./logs) is the folder the
# recordings land in, LFD_ROUTER_PORT (default 7447) the router's port on the host.
name: lfd

x-lfd-base: &lfd-base
  # one image for every service, built once (by the router's `build`), local: never pulled
  image: lfd:latest
  pull_policy: never
  working_dir: /app
  environment:
    LFD_ROUTER: tcp/router:7447
    LFD_SESSION: ${LFD_SESSION:-default}
    LFD_LOG_DIR: /app/logs
  volumes:
    - ${LFD_LOGS:-./logs}:/app/logs
  stop_signal: SIGTERM
  stop_grace_period: 10s
  # `lfd up` restarts a crashed service as docker does (tools/supervisor.py: backoff 1-30 s)
  restart: on-failure

x-lfd-service: &lfd-service
  <<: *lfd-base
  depends_on:
    router:
      condition: service_healthy

services:
  router:
    <<: *lfd-base
    build:
      context: .
      dockerfile: deploy/Dockerfile
      args:
        # without a registry: deploy/base-image.sh, then LFD_BASE_IMAGE=lfd-base:bookworm
        BASE: ${LFD_BASE_IMAGE:-python:3.11-slim-bookworm}
    command: ["python", "-m", "services.router"]
    environment:
      LFD_ROUTER: tcp/127.0.0.1:7447
      LFD_ROUTER_LISTEN: tcp/0.0.0.0:7447
    ports:
      - "127.0.0.1:${LFD_ROUTER_PORT:-7447}:7447"
    healthcheck:
      test: ["CMD", "python", "-m", "services.router", "--check"]
      interval: 2s
      # a Python start and a Zenoh session: seconds on a loaded machine (5 s was not enough at load 25)
      timeout: 20s
      retries: 15
      start_period: 2s

  recorder:
    <<: *lfd-service
    command: ["python", "-m", "services.recorder"]
    # Long enough to drain its queue, finish the chunk and write the MCAP summary.
    stop_grace_period: 30s

  viewer:
    <<: *lfd-service
    # Writes logs/<session>.rrd (open it with `rerun logs/<session>.rrd`); `--serve` for the
    # web viewer, `--viewer-url` for a native one, `--no-images` for a smaller file.
    command: ["python", "-m", "services.viewer"]

  simulator:
    <<: *lfd-service
    # LFD_SIM_MODE=lockstep makes a run reproducible (lfd experiment uses it)
    command: ["python", "-m", "services.simulator", "--mode", "${LFD_SIM_MODE:-realtime}"]
    labels:
      # `lfd down` stops the data source first, so every other service can finish what it
      # was sent before it stops and the recording holds the outputs of every input.
      lfd.stop-first: "true"

  executor:
    <<: *lfd-service
    command: ["python", "-m", "services.executor"]

  perception:
    <<: *lfd-service
    # The marker map is written by the simulated tasks (`lfd markers --out deploy/marker-map.json`).
    command: ["python", "-m", "services.perception", "--marker-map", "deploy/marker-map.json"]

  segmenter:
    <<: *lfd-service
    command: ["python", "-m", "services.segmenter"]

  planner:
    <<: *lfd-service
    command: ["python", "-m", "services.planner"]
