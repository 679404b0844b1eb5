# The whole aip cell in containers: a zenoh router and the four services, on one project network.
#
#   deploy/build-images.sh     # once: builds aip:latest here, no registry needed
#   docker compose up          # (Compose v1: docker-compose up) a full assembly of user 19
#
# The recording lands in ./recordings/ (AIP_RECORDINGS). Settings by environment (or an .env
# file beside this one), with these defaults:
#   AIP_CELL=cell  AIP_TIME_SCALE=10  AIP_FIDELITY=physics  AIP_WIRE=postcard  AIP_SIM_USER=19
#   AIP_MODE=anticipative  AIP_PORT=7447  AIP_BIND=127.0.0.1  AIP_RECORDINGS=./recordings
#   AIP_IMAGE=aip:latest  RUST_LOG=info,zenoh=warn  AIP_LEARN=/var/lib/aip/learned.txt (volume `learned`)
#   AIP_CERTS=./certs  AIP_CERT_HOSTS=   (more names/addresses of the router's host, for other hosts)
# Every link is QUIC (TLS 1.3) with mutual authentication, and the router lets each service put and read
# only its own keys (deploy/zenoh/router.json5). The `certs` service makes a local CA and a
# certificate per service into ./certs on the first `up` (kept afterwards); watching from the
# host takes the operator's:
#   cargo run -p aip -- watch -m client -e quic/localhost:7447 --tls certs --tls-name operator 'aip/**'
# Every key and file is in docs/deploy.md; deploy/README.md has the build paths and how to run
# the sequencer on another host.

x-aip: &aip
  image: ${AIP_IMAGE:-aip:latest}
  # with a registry, `docker compose build` makes the same image by a multi-stage build
  build:
    context: .
    dockerfile: deploy/Dockerfile.build
  init: true
  restart: unless-stopped
  networks: [cell]
  stop_grace_period: 10s

x-env: &env
  AIP_CELL: ${AIP_CELL:-cell}
  # the certificates: /certs/ca.pem and this service's own (AIP_TLS_NAME, set per service)
  AIP_TLS: /certs
  AIP_WIRE: ${AIP_WIRE:-postcard}
  RUST_LOG: ${RUST_LOG:-info,zenoh=warn}
  # client mode, connect to quic/router:7447, no multicast scouting (deploy/zenoh/client.json5)
  ZENOH_CONFIG: /etc/aip/zenoh/client.json5

x-health: &health
  interval: 2s
  timeout: 5s
  retries: 15
  start_period: 5s

x-certs: &certs
  - ${AIP_CERTS:-./certs}:/certs:ro

services:
  # once per `up`: a local CA and a certificate per service in ./certs, made when missing
  # (existing ones are kept; `aip certs --help` adds hosts); then it exits
  certs:
    <<: *aip
    restart: "no"
    command: ["aip", "certs", "--out", "/certs"]
    environment:
      # the names the router is reached by: in the project network, and on the host's loopback
      AIP_CERT_HOSTS: localhost,127.0.0.1,router,${AIP_CERT_HOSTS:-}
    volumes:
      - ${AIP_CERTS:-./certs}:/certs

  router:
    <<: *aip
    command: ["aip-router", "-c", "/etc/aip/zenoh/router.json5"]
    environment:
      RUST_LOG: ${RUST_LOG:-info,zenoh=warn}
      AIP_TLS: /certs
      AIP_TLS_NAME: router
    volumes: *certs
    depends_on:
      certs: { condition: service_completed_successfully }
    ports:
      # QUIC (UDP), on the host's loopback only; AIP_BIND=0.0.0.0 opens it to other hosts (a
      # remote sequencer)
      - "${AIP_BIND:-127.0.0.1}:${AIP_PORT:-7447}:7447/udp"
    healthcheck:
      <<: *health
      test: ["CMD", "/usr/local/bin/aip-health", "-e", "quic/localhost:7447"]

  sequencer:
    <<: *aip
    command: ["aip-sequencer"]
    environment:
      <<: *env
      AIP_TLS_NAME: sequencer
      # the table learns: every finished assembly is appended (crash-safely) to this file in
      # the `learned` volume, and predicted from with the shipped table (docs/predictor.md)
      AIP_LEARN: ${AIP_LEARN:-/var/lib/aip/learned.txt}
    volumes:
      - learned:/var/lib/aip
      - ${AIP_CERTS:-./certs}:/certs:ro
    depends_on:
      router: { condition: service_healthy }
    healthcheck:
      <<: *health
      test: ["CMD", "/usr/local/bin/aip-health", "sequencer"]

  primitives:
    <<: *aip
    command: ["aip-primitives"]
    environment:
      <<: *env
      AIP_TLS_NAME: primitives
      AIP_MODE: ${AIP_MODE:-anticipative}
    volumes: *certs
    depends_on:
      router: { condition: service_healthy }
    healthcheck:
      <<: *health
      test: ["CMD", "/usr/local/bin/aip-health", "primitives"]

  recorder:
    <<: *aip
    command: ["aip-recorder", "--keep-existing", "-o", "/recordings/aip-${AIP_CELL:-cell}.mcap"]
    # on SIGTERM the recorder writes every sample it has taken before it exits: a recorder that
    # fell behind needs longer than the others' 10 s, and a SIGKILL would lose those samples
    stop_grace_period: 60s
    environment:
      <<: *env
      AIP_TLS_NAME: recorder
    volumes:
      - ${AIP_RECORDINGS:-./recordings}:/recordings
      - ${AIP_CERTS:-./certs}:/certs:ro
    depends_on:
      router: { condition: service_healthy }
    healthcheck:
      <<: *health
      test: ["CMD", "/usr/local/bin/aip-health", "recorder"]

  arm-sim:
    <<: *aip
    command: ["aip-arm-sim"]
    environment:
      <<: *env
      AIP_TLS_NAME: arm-sim
      AIP_TIME_SCALE: ${AIP_TIME_SCALE:-10}
      AIP_FIDELITY: ${AIP_FIDELITY:-physics}
      AIP_SIM_USER: ${AIP_SIM_USER:-19}
    volumes: *certs
    # the human starts working when the robot side is up and recording; not waiting for the
    # sequencer, which may run on another host or not at all (the cell is reactive without it)
    depends_on:
      router: { condition: service_healthy }
      primitives: { condition: service_healthy }
      recorder: { condition: service_healthy }
    healthcheck:
      <<: *health
      test: ["CMD", "/usr/local/bin/aip-health", "arm-sim"]

networks:
  cell: {}

volumes:
  learned: {}
