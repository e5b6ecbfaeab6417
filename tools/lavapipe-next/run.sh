#!/usr/bin/env bash
# Runs the cooperative-matrix kernel's tests where it can execute without a GPU: lavapipe of Mesa
# 26 (Debian trixie-backports), which offers 8x8x8 f16 x f16 + f32 cooperative matrices with a fixed
# subgroup of 8, in a Debian trixie chroot (bookworm's Mesa 22 has none, and Mesa 26 needs trixie's
# libc). SAFEUAV_REQUIRE_MATRIX makes a test that finds no matrix units fail instead of skipping,
# and each test must report exactly one test passed, so a renamed test cannot pass by matching none.
# Needs root and Debian's package mirror. The chroot (~750 MB) is kept for reruns where the machine
# keeps it: /var/cache/safeuav/lavapipe-next when writable (a fresh clone then reuses it: CI spends
# minutes on debootstrap otherwise), else target/lavapipe-next; LAVAPIPE_NEXT_ROOT overrides both. One
# older than 14 days is made afresh, so backports' newer Mesa arrives.
#   bash tools/lavapipe-next/run.sh      # builds the test binaries (release, as the README's `cargo test --release`), runs them
set -euo pipefail
cd -P "$(dirname "$0")/../.."    # the physical path: the binaries find their fixtures by it
cache=/var/cache/safeuav
if [ -z "${LAVAPIPE_NEXT_ROOT:-}" ] && mkdir -p "$cache" 2>/dev/null && [ -w "$cache" ]; then
    root=$cache/lavapipe-next
else
    root=${LAVAPIPE_NEXT_ROOT:-$PWD/target/lavapipe-next}
fi
mkdir -p "$(dirname "$root")"
# One run at a time in a chroot (two CI runs on one machine share the cache).
exec 9>"$root.lock"
flock 9
if [ -e "$root/.ready" ] && [ -n "$(find "$root/.ready" -mtime +14)" ]; then
    rm -f "$root/.ready"
fi
mirror=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
log=$root.log
trap 'echo "lavapipe-next: the chroot setup failed; the last of $log:" >&2; tail -20 "$log" >&2 2>/dev/null || true' ERR

if ! [ -e "$root/.ready" ]; then
    # A killed debootstrap may leave its mounts: off before the tree goes, never deleted through.
    if [ -d "$root" ]; then
        grep -o " $root/[^ ]*" /proc/mounts | sort -r | xargs -r -n1 umount -l || true
        rm -rf --one-file-system "$root"
    fi
    : >"$log"
    debootstrap --variant=minbase trixie "$root" "$mirror" >>"$log" 2>&1
    echo "deb $mirror trixie-backports main" >"$root/etc/apt/sources.list.d/backports.list"
    chroot "$root" apt-get update -qq >>"$log" 2>&1
    chroot "$root" env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        -t trixie-backports mesa-vulkan-drivers libvulkan1 >>"$log" 2>&1
    touch "$root/.ready"
fi
trap - ERR
chroot "$root" dpkg-query -W -f='lavapipe-next: ${Package} ${Version}\n' mesa-vulkan-drivers

# The test binary that runs the matrix kernel (the integration tests' one binary, tests/it/), built
# as `cargo test --release` builds it (test harnesses live in deps/; the JSON also lists the safeuav
# binary); the fixtures at the path they were compiled with (CARGO_MANIFEST_DIR).
json=$(cargo test --locked --release --no-run --test it --message-format=json)
bin=$(echo "$json" | sed -n 's/.*"executable":"\([^"]*\)".*/\1/p' | grep '/deps/it-' | tail -1)
[ -x "$bin" ] || { echo "lavapipe-next: no test binary it" >&2; exit 1; }
rm -rf "$root/opt/safeuav" && mkdir -p "$root/opt/safeuav" "$root$PWD/tests"
cp "$bin" "$root/opt/safeuav/it"
rm -rf "$root$PWD/tests/fixtures" && cp -r tests/fixtures "$root$PWD/tests/fixtures"

run() {  # run TEST: exactly that test (module::name), which must pass
    local out
    out=$(chroot "$root" env XDG_RUNTIME_DIR=/tmp SAFEUAV_REQUIRE_GPU=1 SAFEUAV_REQUIRE_MATRIX=1 \
        /opt/safeuav/it "$1" --exact --nocapture 2>&1) || { echo "$out"; echo "lavapipe-next: $1 failed" >&2; return 1; }
    echo "$out" | grep -E "matrix-|test result"
    echo "$out" | grep -q "test result: ok. 1 passed" || { echo "lavapipe-next: $1 did not run" >&2; return 1; }
}
run tuning::the_cooperative_matrix_kernel_matches_the_reference_or_is_refused
run tuning::tuning_times_every_candidate_caches_the_fastest_and_a_bad_cache_never_fails
run ops::every_op_on_the_matrix_units_at_f16_stays_close_to_pytorch
run gpu_golden::the_matrix_kernel_runs_both_nets_as_pytorch_does_at_f16
