#!/usr/bin/env bash
# Builds the module-node board binary for Cortex-M4F (firmware/boards/qemu-m4), runs its self-test
# under QEMU (mps2-an386) and checks the size budgets (flash ≤ 128 KiB, static RAM ≤ 16 KiB); then
# builds the production board firmware/boards/nucleo-g474re and checks it against the STM32G474RE's
# budget minus the store's pages (boards/nucleo-g474re/ci.sh; built, not run: QEMU has no STM32G4).
#
# Installs nothing: it checks its prerequisites and says what is missing. `.ci/run` installs them.
# The LAST line of output is always one JSON object:
#   {"target": "thumbv7em-none-eabihf", "flash_bytes": N, "ram_bytes": N, "qemu_selftest": "pass"|"fail",
#    "qemu_first_boot": "pass"|"fail", "g474_flash_bytes": N, "g474_ram_bytes": N, "g474": "pass"|"fail"}
# flash = text + data, ram = data + bss (arm-none-eabi-size, Berkeley format); the first three
# figures are the QEMU board's, the g474_* ones the NUCLEO-G474RE's (null if not built).
# Exit status: 0 only if both builds, the self-test and all four budgets pass.
set -uo pipefail
cd "$(dirname "$0")/boards/qemu-m4"

TARGET=thumbv7em-none-eabihf
# The QEMU board stands in for a module MCU; the budget is the smallest production target's, the
# STM32G431's 128 KiB (the NUCLEO-G474RE build below has its own, 488 KiB). It was 64 KiB until
# the authenticated service mode (HMAC-SHA256, protocol::auth) and the first-boot provisioning
# path (protocol::provision, firmware::provision) took the node past 65 536 B.
FLASH_BUDGET=$((128 * 1024))
RAM_BUDGET=$((16 * 1024))
TIMEOUT_S=${QEMU_TIMEOUT_S:-60}
ELF=${CARGO_TARGET_DIR:-target}/$TARGET/release/modrob-board-qemu-m4

flash=null
ram=null
selftest=fail
provision=fail
g474_flash=null
g474_ram=null
g474=fail
json() {
    echo "{\"target\": \"$TARGET\", \"flash_bytes\": $flash, \"ram_bytes\": $ram, \"qemu_selftest\": \"$selftest\", \"qemu_first_boot\": \"$provision\", \"g474_flash_bytes\": $g474_flash, \"g474_ram_bytes\": $g474_ram, \"g474\": \"$g474\"}"
}
fail() {
    echo "firmware/ci.sh: $*" >&2
    json
    exit 1
}

# --- prerequisites -------------------------------------------------------------------------
missing=()
command -v cargo >/dev/null || missing+=("cargo (the Rust toolchain)")
if command -v rustup >/dev/null; then
    rustup target list --installed 2>/dev/null | grep -qx "$TARGET" || missing+=("Rust target $TARGET (rustup target add $TARGET)")
else
    rustc --print sysroot >/dev/null 2>&1 && [ -d "$(rustc --print sysroot)/lib/rustlib/$TARGET" ] \
        || missing+=("Rust target $TARGET (rustup target add $TARGET)")
fi
command -v qemu-system-arm >/dev/null || missing+=("qemu-system-arm (apt-get install qemu-system-arm)")
command -v arm-none-eabi-size >/dev/null || missing+=("arm-none-eabi-size (apt-get install binutils-arm-none-eabi)")
command -v timeout >/dev/null || missing+=("timeout (coreutils)")
if [ ${#missing[@]} -gt 0 ]; then
    for m in "${missing[@]}"; do echo "firmware/ci.sh: missing prerequisite: $m" >&2; done
    fail "prerequisites missing (see above); .ci/run installs them"
fi

# --- build (release: opt-level "z", LTO, one codegen unit; see boards/qemu-m4/Cargo.toml) ----
echo "== firmware: build board qemu-m4 ($TARGET, release)"
cargo build --release --locked 2>&1 || fail "build failed"
[ -f "$ELF" ] || fail "no ELF at $ELF"

# --- sizes ----------------------------------------------------------------------------------
read -r text data bss _ < <(arm-none-eabi-size "$ELF" | awk 'NR == 2 { print $1, $2, $3 }')
flash=$((text + data))
ram=$((data + bss))
echo "== firmware: text $text, data $data, bss $bss -> flash $flash B (budget $FLASH_BUDGET), static RAM $ram B (budget $RAM_BUDGET)"

# --- self-test under QEMU -----------------------------------------------------------------
echo "== firmware: self-test under qemu-system-arm -machine mps2-an386 (timeout ${TIMEOUT_S}s)"
log=$(mktemp)
timeout "$TIMEOUT_S" qemu-system-arm -machine mps2-an386 -cpu cortex-m4 \
    -semihosting-config enable=on,target=native -nographic -monitor none -serial none \
    -kernel "$ELF" </dev/null | tee "$log"
rc=${PIPESTATUS[0]}
if [ "$rc" -eq 0 ] && grep -qx "selftest: pass" "$log"; then
    selftest=pass
elif [ "$rc" -eq 124 ]; then
    echo "firmware/ci.sh: self-test timed out after ${TIMEOUT_S}s" >&2
else
    echo "firmware/ci.sh: self-test failed (qemu exit status $rc)" >&2
fi
rm -f "$log"

# --- first boot from a provisioning blob (protocol::provision), twice more under QEMU ----------
# The build script wrote a good and a corrupt blob; QEMU's loader device puts one at 0x00300000
# (src/selftest.rs BLOB_ADDR) before the image starts. Good: the node moves it into its empty
# store, serves it over the link, ignores it on the next boot. Corrupt: refused, the node stays
# unprovisioned and silent on the cyclic ids.
provision=fail
# The newest build directory's blobs (older builds of the board may have left others).
blob_dir=$(dirname "$(find "${CARGO_TARGET_DIR:-target}/$TARGET/release/build" -name provision_good.blob -printf '%T@ %p\n' | sort -n | tail -n 1 | cut -d' ' -f2-)")
if [ -f "$blob_dir/provision_good.blob" ] && [ -f "$blob_dir/provision_corrupt.blob" ]; then
    provision=pass
    for kind in good corrupt; do
        expect="selftest: blob: provisioning"
        [ "$kind" = corrupt ] && expect="selftest: blob: corrupt (must be refused)"
        echo "== firmware: first boot with the $kind provisioning blob"
        log=$(mktemp)
        timeout "$TIMEOUT_S" qemu-system-arm -machine mps2-an386 -cpu cortex-m4 \
            -semihosting-config enable=on,target=native -nographic -monitor none -serial none \
            -device loader,file="$blob_dir/provision_$kind.blob",addr=0x00300000 \
            -kernel "$ELF" </dev/null | tee "$log"
        rc=${PIPESTATUS[0]}
        if [ "$rc" -ne 0 ] || ! grep -qx "selftest: pass" "$log" || ! grep -qxF "$expect" "$log"; then
            echo "firmware/ci.sh: first boot with the $kind blob failed (qemu exit status $rc)" >&2
            provision=fail
        fi
        rm -f "$log"
    done
else
    echo "firmware/ci.sh: the build wrote no provisioning blobs" >&2
fi

# --- production board: NUCLEO-G474RE (build and size budget only) -------------------------
log=$(mktemp)
bash ../nucleo-g474re/ci.sh | tee "$log"
[ "${PIPESTATUS[0]}" -eq 0 ] && g474=pass
last=$(tail -n 1 "$log")
g474_flash=$(sed -n 's/.*"flash_bytes": \([0-9][0-9]*\).*/\1/p' <<<"$last")
g474_ram=$(sed -n 's/.*"ram_bytes": \([0-9][0-9]*\).*/\1/p' <<<"$last")
g474_flash=${g474_flash:-null}
g474_ram=${g474_ram:-null}
rm -f "$log"

status=0
[ "$selftest" = pass ] || status=1
[ "$provision" = pass ] || status=1
[ "$g474" = pass ] || { echo "firmware/ci.sh: board nucleo-g474re failed (build or budget, see above)" >&2; status=1; }
if [ "$flash" -gt "$FLASH_BUDGET" ]; then echo "firmware/ci.sh: flash $flash B exceeds $FLASH_BUDGET B" >&2; status=1; fi
if [ "$ram" -gt "$RAM_BUDGET" ]; then echo "firmware/ci.sh: static RAM $ram B exceeds $RAM_BUDGET B" >&2; status=1; fi
json
exit $status
