#!/usr/bin/env bash
# Stages what tools/gpu/device_run.sh needs on the lent machine into .dev/ (ignored by git): the
# release binary, ../shared/peers, and the Vulkan loader's Debian packages (device README).
set -euo pipefail
cd "$(dirname "$0")/../.."
grep -qx '/.dev/' .git/info/exclude || echo /.dev/ >> .git/info/exclude
mkdir -p .dev/gl /tmp/amd64/partial
cp target/release/safeuav .dev/
# The integration tests' binary (tests/it/): its tuning module runs the cooperative-matrix kernel
# against the CPU reference where the adapter has cooperative matrices (here only Mesa 26's lavapipe
# has them, 8x8x8 emulated: tools/lavapipe-next/; a GPU's 16x16x16 tensor-core path runs only there).
test_bin=$(cargo test --release --no-run --test it --message-format=json 2>/dev/null \
    | sed -n 's/.*"executable":"\([^"]*\)".*/\1/p' | grep '/deps/it-' | tail -1)
cp "$test_bin" .dev/it-test
rm -rf .dev/peers && cp -r ../shared/peers .dev/peers
o='-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 -oDir::State::Lists=/tmp/amd64'
if ! ls .dev/gl/*.deb >/dev/null 2>&1; then
    apt-get $o update -qq
    (cd .dev/gl && apt-get $o download libvulkan1)
fi
du -sh .dev
