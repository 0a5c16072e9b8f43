# One host of a multi-host deployment (deploy/README.md), with docker compose:
#   LFD_HOST=host-b LFD_ROUTER_PEERS=tls/host-a:7447 \
#     docker compose -f docker-compose.yml -f deploy/multihost/compose.host.yml up router executor planner segmenter
# Every container shares the host's network (the router listens on the host's TLS port, the
# services reach it on localhost), mounts the host's certificate folder, and the router
# enforces the access control. Start on each host only the services that run there.
x-host: &host
  network_mode: host
  volumes:
    - ./logs:/app/logs
    - ${LFD_TLS_HOST_DIR:-/etc/lfd/tls}:/etc/lfd/tls:ro
  environment:
    LFD_ROUTER: tls/localhost:7447
    LFD_TLS_DIR: /etc/lfd/tls
    LFD_SESSION: ${LFD_SESSION:-default}
    LFD_LOG_DIR: /app/logs

services:
  router:
    <<: *host
    ports: !reset []
    command: ["python", "-m", "services.router", "--acl", "topics"]
    environment:
      LFD_ROUTER: tls/localhost:7447
      LFD_TLS_DIR: /etc/lfd/tls
      LFD_ROUTER_LISTEN: tls/0.0.0.0:7447
      LFD_ROUTER_PEERS: ${LFD_ROUTER_PEERS:-}
  recorder:
    <<: *host
  viewer:
    <<: *host
  simulator:
    <<: *host
  executor:
    <<: *host
  perception:
    <<: *host
  segmenter:
    <<: *host
    # the chains on a Dask cluster (docs/cluster.md) when these are set in the shell
    environment:
      LFD_ROUTER: tls/localhost:7447
      LFD_TLS_DIR: /etc/lfd/tls
      LFD_SESSION: ${LFD_SESSION:-default}
      LFD_LOG_DIR: /app/logs
      LFD_SEGMENTER_EXECUTOR: ${LFD_SEGMENTER_EXECUTOR:-local}
      LFD_DASK_SCHEDULER: ${LFD_DASK_SCHEDULER:-}
  planner:
    <<: *host
