#!/usr/bin/env bash
# Runs the cooperative-matrix kernel's tests where it can execute without a GPU: lavapipe of Mesa
# 26 (Debian trixie-backports), which offers 8x8x8 f16 x f16 + f32 cooperative matrices with a fixed
# subgroup of 8, in a Debian trixie chroot (bookworm's Mesa 22 has none, and Mesa 26 needs trixie's
# libc). SAFEUAV_REQUIRE_MATRIX makes a test that finds no matrix units fail instead of skipping.
# Needs root and Debian's package mirror; the chroot (~0.5 GB) is kept under target/ for reruns.
#   bash tools/lavapipe-next/run.sh            # build the test binaries (debug, as `cargo test`), run
set -euo pipefail
cd "$(dirname "$0")/../.."
root=${LAVAPIPE_NEXT_ROOT:-$PWD/target/lavapipe-next}
mirror=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
if ! [ -e "$root/.ready" ]; then
    rm -rf "$root"
    debootstrap --variant=minbase trixie "$root" "$mirror" >"$root.log" 2>&1 || { tail -20 "$root.log"; exit 1; }
    echo "deb $mirror trixie-backports main" >"$root/etc/apt/sources.list.d/backports.list"
    chroot "$root" apt-get update -qq >>"$root.log" 2>&1
    chroot "$root" env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        -t trixie-backports mesa-vulkan-drivers libvulkan1 >>"$root.log" 2>&1
    touch "$root/.ready"
fi
chroot "$root" dpkg-query -W -f='lavapipe-next: ${Package} ${Version}\n' mesa-vulkan-drivers

# The three tests that run the matrix kernel, built as `cargo test` builds them; the fixtures at the
# path the binaries were compiled with (CARGO_MANIFEST_DIR).
bins=$(cargo test --locked --no-run --test tuning --test ops --test gpu_golden --message-format=json 2>/dev/null \
    | sed -n 's/.*"executable":"\([^"]*\)".*/\1/p')
mkdir -p "$root/opt/safeuav" "$root$PWD/tests"
rm -rf "$root$PWD/tests/fixtures" && cp -r tests/fixtures "$root$PWD/tests/fixtures"
for b in $bins; do cp "$b" "$root/opt/safeuav/$(basename "$b" | sed 's/-[0-9a-f]*$//')"; done
run() { chroot "$root" env XDG_RUNTIME_DIR=/tmp SAFEUAV_REQUIRE_GPU=1 SAFEUAV_REQUIRE_MATRIX=1 "$@"; }
run /opt/safeuav/tuning the_cooperative_matrix_kernel_matches_the_reference_or_is_refused --exact --nocapture
run /opt/safeuav/ops every_op_on_the_matrix_units_at_f16_stays_close_to_pytorch --exact
run /opt/safeuav/gpu_golden the_matrix_kernel_runs_both_nets_as_pytorch_does_at_f16 --exact --nocapture
