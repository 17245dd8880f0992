#!/usr/bin/env bash
# Regenerates the committed V4L2 bindings from the kernel headers, with the bindgen version
# v4l2-sys-mit 0.3.0 uses. Needs libclang and the aarch64 cross headers:
#   apt-get install libclang-dev linux-libc-dev libc6-dev-arm64-cross
#   cargo install bindgen-cli --version 0.65.1 --locked
set -euo pipefail
cd "$(dirname "$0")"
bindgen --version | grep -q '^bindgen 0\.65\.' || { echo "bindgen-cli 0.65 needed (see above)" >&2; exit 1; }
bindgen wrapper.h -o src/bindings/x86_64.rs -- --target=x86_64-unknown-linux-gnu
bindgen wrapper.h -o src/bindings/aarch64.rs -- --target=aarch64-unknown-linux-gnu \
  -I/usr/aarch64-linux-gnu/include
echo "regenerated src/bindings/{x86_64,aarch64}.rs"
