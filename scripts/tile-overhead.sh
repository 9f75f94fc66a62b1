#!/usr/bin/env bash
# What a render farm's tiles cost beyond the pixels (docs/benchmarks.md, "Render farm"): the
# CPU time of N tile processes rendering from one maps file, against the CPU time of the
# single render's pixel pass. Every process runs on one thread, so CPU time is not inflated by
# idle workers, and is measured as user + system time (the machine is shared: CPU time, not
# wall time, is what the comparison needs).
#
# Usage: scripts/tile-overhead.sh [SCENE] [TILES] [--set KEY=VALUE ...]
#   (default scenes/smoky-box.toml, 16 tiles)
# Prints the prepare time, the file's size per photon, the pixel pass's CPU time, the tiles'
# summed CPU time and their ratio.
set -euo pipefail
cd "$(dirname "$0")/.."
scene=${1:-scenes/smoky-box.toml}
tiles=${2:-16}
shift $(($# > 2 ? 2 : $#))
bin=${BEAMRAD:-target/release/beamrad}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# CPU seconds (user + system) of one command.
cpu() {
  /usr/bin/time -f "%U %S" -o "$work/time" "$@" >/dev/null
  awk '{ printf "%.3f", $1 + $2 }' "$work/time"
}

prepare=$(cpu "$bin" prepare "$scene" "$@" -o "$work/maps.bpm" --stats "$work/prepare.json" --threads 1 --quiet)
bytes=$(stat -c %s "$work/maps.bpm")
photons=$(python3 -c "import json,sys; m=json.load(open(sys.argv[1]))['maps']; print(sum(v['photons_stored'] for v in m.values()))" "$work/prepare.json")

full=$(cpu "$bin" render "$scene" "$@" --maps "$work/maps.bpm" -o "$work/full.pfm" --threads 1 --quiet)
# The same process rendering one pixel: start-up, scene, world and maps file, no pixel pass.
one=$(cpu "$bin" render "$scene" "$@" --maps "$work/maps.bpm" --crop 0,0,1,1 -o "$work/one.pfm" --threads 1 --quiet)
sum=0
for ((i = 0; i < tiles; i++)); do
  t=$(cpu "$bin" render "$scene" "$@" --maps "$work/maps.bpm" --tile "$i/$tiles" -o "$work/tile-$i.pfm" --threads 1 --quiet)
  sum=$(awk -v a="$sum" -v b="$t" 'BEGIN { printf "%.3f", a + b }')
done
"$bin" assemble "$work"/tile-*.pfm -o "$work/assembled.pfm" --quiet
cmp -s "$work/assembled.pfm" "$work/full.pfm" || { echo "assembled tiles differ from the full render" >&2; exit 1; }

awk -v prep="$prepare" -v bytes="$bytes" -v photons="$photons" -v full="$full" -v one="$one" \
  -v sum="$sum" -v n="$tiles" 'BEGIN {
  pass = full - one
  printf "prepare: %.2f CPU s; maps file %.1f MB, %.1f bytes per photon (%d photons)\n", prep, bytes / 1e6, bytes / photons, photons
  printf "per process without pixels (start-up, scene, world, maps load): %.2f CPU s\n", one
  printf "single render from the file: %.2f CPU s, of which the pixel pass %.2f\n", full, pass
  printf "%d tiles: %.2f CPU s in all = %.3fx the pixel pass\n", n, sum, sum / pass
}'
