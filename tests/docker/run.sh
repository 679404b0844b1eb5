#!/usr/bin/env bash
# The docker compose tests (tests/docker/compose_test.py), when a Docker engine answers; says
# clearly when it skips. Builds the image from the test build's binaries (deploy/build-images.sh
# --profile dev): no registry, no release build.
#   tests/docker/run.sh                 build the image, run the tests
#   AIP_DOCKER_PROFILE=release tests/docker/run.sh
#   AIP_DOCKER_NO_CARGO=1 tests/docker/run.sh   use the binaries already built (CI: those of
#                                      the test build; a `cargo build -p ...` here would resolve
#                                      features without the tests' and rebuild zenoh)
set -euo pipefail
cd "$(dirname "$0")/../.."

if ! timeout 20 docker info >/dev/null 2>&1; then
  echo "SKIPPED the docker compose tests: no Docker engine answers (docker info failed)"
  exit 0
fi
if ! docker compose version >/dev/null 2>&1 && ! command -v docker-compose >/dev/null; then
  echo "SKIPPED the docker compose tests: neither 'docker compose' nor 'docker-compose' is installed"
  exit 0
fi
profile=${AIP_DOCKER_PROFILE:-dev}
image=aip:test-$$
nocargo=()
[ "${AIP_DOCKER_NO_CARGO:-0}" = 1 ] && nocargo=(--no-cargo)
bash deploy/build-images.sh --profile "$profile" --tag "$image" "${nocargo[@]}"
dir=target/debug
[ "$profile" = dev ] || dir=target/$profile
rc=0
python3 tests/docker/compose_test.py --image "$image" --aip "$dir/aip" || rc=$?
docker image rm -f "$image" >/dev/null 2>&1 || true
exit $rc
