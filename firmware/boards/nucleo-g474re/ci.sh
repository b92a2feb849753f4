#!/usr/bin/env bash
# Builds the NUCLEO-G474RE board binary (firmware/boards/nucleo-g474re, release, --locked) and
# checks its size against the STM32G474RE's budget minus the store's pages:
#   flash (text + data) ≤ 512 KiB − 16 KiB store − 8 KiB provisioning blob = 488 KiB (memory.x's FLASH),
#   static RAM (data + bss) ≤ 128 KiB (memory.x's RAM; the rest is stack).
# Not run: QEMU emulates no STM32G4 (the node's logic runs under QEMU in boards/qemu-m4).
#
# Installs nothing: it checks its prerequisites and says what is missing. `.ci/run` installs them.
# The LAST line of output is always one JSON object:
#   {"board": "nucleo-g474re", "target": "thumbv7em-none-eabihf", "flash_bytes": N, "flash_budget": N,
#    "ram_bytes": N, "ram_budget": N, "build": "pass"|"fail"}
# flash = text + data, ram = data + bss (arm-none-eabi-size, Berkeley format).
# Exit status: 0 only if the build and both budgets pass.
set -uo pipefail
cd "$(dirname "$0")"

TARGET=thumbv7em-none-eabihf
STORE_BYTES=$((16 * 1024))
BLOB_BYTES=$((8 * 1024))
FLASH_BUDGET=$((512 * 1024 - STORE_BYTES - BLOB_BYTES))
RAM_BUDGET=$((128 * 1024))
ELF=${CARGO_TARGET_DIR:-target}/$TARGET/release/modrob-board-nucleo-g474re

flash=null
ram=null
build=fail
json() {
    echo "{\"board\": \"nucleo-g474re\", \"target\": \"$TARGET\", \"flash_bytes\": $flash, \"flash_budget\": $FLASH_BUDGET, \"ram_bytes\": $ram, \"ram_budget\": $RAM_BUDGET, \"build\": \"$build\"}"
}
fail() {
    echo "firmware/boards/nucleo-g474re/ci.sh: $*" >&2
    json
    exit 1
}

missing=()
command -v cargo >/dev/null || missing+=("cargo (the Rust toolchain)")
if command -v rustup >/dev/null; then
    rustup target list --installed 2>/dev/null | grep -qx "$TARGET" || missing+=("Rust target $TARGET (rustup target add $TARGET)")
fi
command -v arm-none-eabi-size >/dev/null || missing+=("arm-none-eabi-size (apt-get install binutils-arm-none-eabi)")
if [ ${#missing[@]} -gt 0 ]; then
    for m in "${missing[@]}"; do echo "firmware/boards/nucleo-g474re/ci.sh: missing prerequisite: $m" >&2; done
    fail "prerequisites missing (see above); .ci/run installs them"
fi

# The store's size here must match src/store_flash.rs and memory.x.
grep -q "LENGTH = $((FLASH_BUDGET / 1024))K" memory.x || fail "memory.x's FLASH is not $((FLASH_BUDGET / 1024))K (512K minus the store and the blob region)"

echo "== firmware: build board nucleo-g474re ($TARGET, release, --locked)"
cargo build --release --locked 2>&1 || fail "build failed"
[ -f "$ELF" ] || fail "no ELF at $ELF"
build=pass

read -r text data bss _ < <(arm-none-eabi-size "$ELF" | awk 'NR == 2 { print $1, $2, $3 }')
flash=$((text + data))
ram=$((data + bss))
echo "== firmware: nucleo-g474re text $text, data $data, bss $bss -> flash $flash B (budget $FLASH_BUDGET), static RAM $ram B (budget $RAM_BUDGET)"

status=0
if [ "$flash" -gt "$FLASH_BUDGET" ]; then echo "nucleo-g474re: flash $flash B exceeds $FLASH_BUDGET B" >&2; status=1; fi
if [ "$ram" -gt "$RAM_BUDGET" ]; then echo "nucleo-g474re: static RAM $ram B exceeds $RAM_BUDGET B" >&2; status=1; fi
json
exit $status
