#!/usr/bin/env bash
# Regenerates a comparison of the default scene that the README once showed (docs/img/box-*.png;
# docs/results.md's sweeps superseded its numbers, and it ran before the scene turned final
# gathering on): a `path` reference, then the beam and the conventional estimate on the same
# photon map (same seed and photon settings give the same map), with their times and errors
# against the reference.
# Usage: scripts/readme-figures.sh [SIZE] [PATH_SPP]   (defaults 256 and 1024)
set -euo pipefail
cd "$(dirname "$0")/.."
size=${1:-256}
spp=${2:-1024}
bin=target/release/beamrad
out=docs/img
mkdir -p "$out"
common=(--set render.width="$size" --set render.height="$size" --quiet)
"$bin" render scenes/smoky-box.toml --estimator path --set integrator.path_spp="$spp" "${common[@]}" \
  -o "$out/box-path.exr" -o "$out/box-path.png" --stats "$out/box-path.json"
for est in beam conventional; do
  "$bin" render scenes/smoky-box.toml --estimator "$est" "${common[@]}" \
    -o "$out/box-$est.exr" -o "$out/box-$est.png" --stats "$out/box-$est.json"
done
for est in beam conventional path; do
  secs=$(python3 -c "import json,sys; s=json.load(open('$out/box-$est.json'))['seconds']; print('%.1f s (render %.1f s)' % (s['total'], s['render']))")
  echo "$est: $secs"
done
for est in beam conventional; do
  echo "$est vs path:"; "$bin" compare "$out/box-$est.exr" "$out/box-path.exr"
done
# The 250k-photon workload of that comparison, and the smoke just
# below the light, where fireflies would show.
"$bin" render scenes/smoky-box.toml --set integrator.volume_photons=250000 "${common[@]}" \
  -o "$out/box-beam-250k.exr" --stats "$out/box-beam-250k.json"
python3 -c "import json; s=json.load(open('$out/box-beam-250k.json'))['seconds']; print('beam 250k: %.2f s (render %.2f s)' % (s['total'], s['render']))"
echo "beam 250k vs path:"; "$bin" compare "$out/box-beam-250k.exr" "$out/box-path.exr"
echo "beam 250k vs path, below the light:"; "$bin" compare "$out/box-beam-250k.exr" "$out/box-path.exr" --crop 64,36,192,80
rm -f "$out"/box-*.exr "$out"/box-beam-250k.json
