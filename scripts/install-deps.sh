#!/usr/bin/env bash
# Installs what beamrad needs on Debian 12 when it is missing: the C/C++ libraries (Embree 3,
# OpenImageIO, OpenVDB and the Boost headers OpenVDB's own headers include), libclang for
# bindgen, pkg-config and a C++ compiler, then checks for cargo. With --test, also what the
# test suite alone needs: Slurm and munge, whose daemons tests/slurm.sh starts on this machine.
set -euo pipefail
# fonts-dejavu-core: the font of `beamrad sweep`'s plot (read at run time; no font, no text).
pkgs=(libembree-dev libopenimageio-dev libopenvdb-dev libboost-dev libclang-dev pkg-config g++ fonts-dejavu-core)
case "${1:-}" in
  "") ;;
  --test) pkgs+=(slurm-wlm munge) ;;
  *) echo "usage: $0 [--test]" >&2; exit 2 ;;
esac
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing: ${missing[*]}" >&2
  sudo=""; [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get update -qq
  # Without a policy-rc.d, the packages' scripts would start munged and slurmctld as system
  # services; the test starts its own daemons with their own configuration.
  policy=/usr/sbin/policy-rc.d
  if [[ " ${missing[*]} " == *" slurm-wlm "* || " ${missing[*]} " == *" munge "* ]] && [ ! -e "$policy" ]; then
    printf '#!/bin/sh\nexit 101\n' | $sudo tee "$policy" >/dev/null
    $sudo chmod 755 "$policy"
    trap '$sudo rm -f "$policy"' EXIT
  fi
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
if ! command -v cargo >/dev/null 2>&1; then
  if [ -x "$HOME/.cargo/bin/cargo" ]; then
    echo "cargo is in ~/.cargo/bin but not on PATH: add it (export PATH=\$HOME/.cargo/bin:\$PATH)" >&2
    exit 1
  elif command -v rustup >/dev/null 2>&1; then
    rustup default stable
  else
    echo "no cargo found: installing Debian's (it may be older than beamrad's minimum, Rust 1.80)" >&2
    sudo=""; [ "$(id -u)" -eq 0 ] || sudo="sudo"
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends cargo >/dev/null
  fi
fi
