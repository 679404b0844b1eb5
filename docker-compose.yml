# The whole aip cell in containers: a zenoh router and the four services, on one project network.
#
#   deploy/build-images.sh     # once: builds aip:latest here, no registry needed
#   docker compose up          # (Compose v1: docker-compose up) a full assembly of user 19
#
# Watch it from the host, through the router's port on the host's loopback:
#   cargo run -p aip -- watch -m client -e tcp/127.0.0.1:7447 'aip/**'
#   zenoh subscribe -m client -e tcp/127.0.0.1:7447 -k 'aip/**'     (PyPI zenoh-cli)
# The recording lands in ./recordings/ (AIP_RECORDINGS). Settings by environment (or an .env
# file beside this one), with these defaults:
#   AIP_CELL=cell  AIP_TIME_SCALE=10  AIP_FIDELITY=physics  AIP_WIRE=postcard  AIP_SIM_USER=19
#   AIP_MODE=anticipative  AIP_PORT=7447  AIP_BIND=127.0.0.1  AIP_RECORDINGS=./recordings
#   AIP_IMAGE=aip:latest  RUST_LOG=info,zenoh=warn  AIP_LEARN=/var/lib/aip/learned.txt (volume `learned`)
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
  AIP_WIRE: ${AIP_WIRE:-postcard}
  RUST_LOG: ${RUST_LOG:-info,zenoh=warn}
  # client mode, connect to tcp/router:7447, no multicast scouting (deploy/zenoh/client.json5)
  ZENOH_CONFIG: /etc/aip/zenoh/client.json5

x-health: &health
  interval: 2s
  timeout: 5s
  retries: 15
  start_period: 5s

services:
  router:
    <<: *aip
    command: ["aip-router", "-c", "/etc/aip/zenoh/router.json5"]
    environment:
      RUST_LOG: ${RUST_LOG:-info,zenoh=warn}
    ports:
      # the host's loopback only; AIP_BIND=0.0.0.0 opens it to other hosts (a remote sequencer)
      - "${AIP_BIND:-127.0.0.1}:${AIP_PORT:-7447}:7447"
    healthcheck:
      <<: *health
      test: ["CMD", "/usr/local/bin/aip-health", "-e", "tcp/127.0.0.1:7447"]

  sequencer:
    <<: *aip
    command: ["aip-sequencer"]
    environment:
      <<: *env
      # the table learns: every finished assembly is appended (crash-safely) to this file in
      # the `learned` volume, and predicted from with the shipped table (docs/predictor.md)
      AIP_LEARN: ${AIP_LEARN:-/var/lib/aip/learned.txt}
    volumes:
      - learned:/var/lib/aip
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
      AIP_MODE: ${AIP_MODE:-anticipative}
    depends_on:
      router: { condition: service_healthy }
    healthcheck:
      <<: *health
      test: ["CMD", "/usr/local/bin/aip-health", "primitives"]

  recorder:
    <<: *aip
    command: ["aip-recorder", "--keep-existing", "-o", "/recordings/aip-${AIP_CELL:-cell}.mcap"]
    environment:
      <<: *env
    volumes:
      - ${AIP_RECORDINGS:-./recordings}:/recordings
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
      AIP_TIME_SCALE: ${AIP_TIME_SCALE:-10}
      AIP_FIDELITY: ${AIP_FIDELITY:-physics}
      AIP_SIM_USER: ${AIP_SIM_USER:-19}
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
