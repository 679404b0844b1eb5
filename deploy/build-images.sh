#!/usr/bin/env bash
# Builds the aip image on a machine that reaches no container registry: cargo builds the binaries
# here, and they go into an image FROM scratch together with the shared libraries they load
# (found with ldd) and the zenoh configs. Nothing is pulled.
#
#   deploy/build-images.sh                 release build, image aip:latest
#   deploy/build-images.sh --profile dev   reuse the test build's binaries (what CI does)
#   deploy/build-images.sh --tag aip:mine --no-cargo
#
# With a registry, the ordinary multi-stage build does the same: docker compose build
# (deploy/Dockerfile.build). See deploy/README.md.
set -euo pipefail
cd "$(dirname "$0")/.."

profile=release
tag=${AIP_IMAGE:-aip:latest}
cargo=1
while [ $# -gt 0 ]; do
  case "$1" in
    --profile) profile=$2; shift 2 ;;
    --tag) tag=$2; shift 2 ;;
    --no-cargo) cargo=0; shift ;;
    -h|--help) sed -n '2,12p' "$0"; exit 0 ;;
    *) echo "build-images.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
tdir=${CARGO_TARGET_DIR:-target}
case "$profile" in
  dev) dir=$tdir/debug ;;
  *) dir=$tdir/$profile ;;
esac

bins=(aip-router aip-health aip-sequencer aip-primitives aip-arm-sim aip-recorder aip)
t0=$(date +%s)
if [ "$cargo" = 1 ]; then
  echo "== cargo build --profile $profile (the binaries of the image)"
  cargo build --locked --profile "$profile" -p aip-node -p aip-sequencer -p aip-primitives -p aip-arm-sim -p aip-recorder -p aip --bins
fi
for b in "${bins[@]}"; do
  [ -x "$dir/$b" ] || { echo "build-images.sh: $dir/$b is missing: build it (drop --no-cargo)" >&2; exit 1; }
done
t1=$(date +%s)

echo "== image context ($tdir/deploy/context)"
ctx=$tdir/deploy/context
rm -rf "$ctx"
root=$ctx/rootfs
mkdir -p "$root/usr/local/bin" "$root/etc/aip/zenoh" "$root/recordings" "$root/tmp"
chmod 1777 "$root/tmp"
for b in "${bins[@]}"; do
  # debug info stays on the build machine; the image gets the code
  objcopy --strip-debug "$dir/$b" "$root/usr/local/bin/$b"
done
# the shared libraries the binaries load (glibc, libgcc_s, the loader), at the same paths
for b in "${bins[@]}"; do
  ldd "$dir/$b" | awk '/=> \// {print $3} /^\s*\/[^ ]+ \(/ {print $1}'
done | sort -u | while read -r lib; do
  mkdir -p "$root$(dirname "$lib")"
  cp -L "$lib" "$root$lib"
done
# the loader is also looked for where the ELF header says (usually /lib64/ld-linux-x86-64.so.2)
interp=$(readelf -l "$dir/aip-router" | sed -n 's/.*interpreter: \(.*\)]/\1/p')
if [ -n "$interp" ] && [ ! -e "$root$interp" ]; then
  mkdir -p "$root$(dirname "$interp")"
  cp -L "$interp" "$root$interp"
fi
cp deploy/zenoh/*.json5 "$root/etc/aip/zenoh/"
printf 'hosts: files dns\n' > "$root/etc/nsswitch.conf"
printf 'root:x:0:0:root:/:/usr/local/bin/aip\naip:x:1000:1000:aip:/recordings:/usr/local/bin/aip\n' > "$root/etc/passwd"
printf 'root:x:0:\naip:x:1000:\n' > "$root/etc/group"
cp deploy/Dockerfile.scratch "$ctx/Dockerfile"
du -sh "$root" | awk '{print "   rootfs " $1}'

echo "== docker build -t $tag (FROM scratch)"
docker build --quiet -t "$tag" \
  --label "org.opencontainers.image.revision=$(git rev-parse --short HEAD 2>/dev/null || echo unknown)" \
  --label "org.opencontainers.image.source=aip" \
  --label "aip.profile=$profile" \
  "$ctx"
t2=$(date +%s)
docker image ls "$tag" --format '   {{.Repository}}:{{.Tag}} {{.ID}} {{.Size}}'
echo "== built $tag: cargo $((t1 - t0)) s, image $((t2 - t1)) s"
