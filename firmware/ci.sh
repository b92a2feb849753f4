#!/usr/bin/env bash
# Builds the module-node board binary for Cortex-M4F (firmware/boards/qemu-m4), runs its self-test
# under QEMU (mps2-an386) and checks the size budgets (flash ≤ 128 KiB, static RAM ≤ 16 KiB).
#
# Installs nothing: it checks its prerequisites and says what is missing. `.ci/run` installs them.
# The LAST line of output is always one JSON object:
#   {"target": "thumbv7em-none-eabihf", "flash_bytes": N, "ram_bytes": N, "qemu_selftest": "pass"|"fail"}
# flash = text + data, ram = data + bss (arm-none-eabi-size, Berkeley format).
# Exit status: 0 only if the build, the self-test and both budgets pass.
set -uo pipefail
cd "$(dirname "$0")/boards/qemu-m4"

TARGET=thumbv7em-none-eabihf
# 128 KiB: the authenticated service mode (HMAC-SHA256, protocol::auth) pushed the node past
# 64 KiB. The production target MCUs (STM32G431 / STM32G474) have 128 / 512 KiB of flash; the
# QEMU mps2-an386 board is only a stand-in for them.
FLASH_BUDGET=$((128 * 1024))
RAM_BUDGET=$((16 * 1024))
TIMEOUT_S=${QEMU_TIMEOUT_S:-60}
ELF=${CARGO_TARGET_DIR:-target}/$TARGET/release/modrob-board-qemu-m4

flash=null
ram=null
selftest=fail
json() {
    echo "{\"target\": \"$TARGET\", \"flash_bytes\": $flash, \"ram_bytes\": $ram, \"qemu_selftest\": \"$selftest\"}"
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

status=0
[ "$selftest" = pass ] || status=1
if [ "$flash" -gt "$FLASH_BUDGET" ]; then echo "firmware/ci.sh: flash $flash B exceeds $FLASH_BUDGET B" >&2; status=1; fi
if [ "$ram" -gt "$RAM_BUDGET" ]; then echo "firmware/ci.sh: static RAM $ram B exceeds $RAM_BUDGET B" >&2; status=1; fi
json
exit $status
