#!/usr/bin/env bash
# Pinocchio 4.1 against `modrob bench` on the 6-DOF arm of Giusti Tab. 3.4 (`lwa4p`), back to
# back on the same machine: builds host/benches/pinocchio_tab34.cpp exactly as its header says,
# runs it, runs `cargo run --release --bin modrob -- bench --assembly lwa4p --json`, and prints ns
# per call of both and the ratios ours / Pinocchio (lower is better), plus the control cycle in
# units of one NEA call. Both sides: 64 varied states, median over batches of 1000 calls.
#
# Usage: host/benches/pinocchio_compare.sh [--calls N]   (N: calls per algorithm for modrob bench)
# Environment: PINENV (venv with the `pin` + `cmeel-eigen` wheels, created if missing; default
# /tmp/pinenv), CARGO_TARGET_DIR (the C++ binary goes to $CARGO_TARGET_DIR/pinocchio/, default
# <repo>/target — never into the source tree), RUN_PREFIX (a command both timed runs are wrapped
# in, e.g. RUN_PREFIX="chrt -f 10" on a machine busy with other jobs: batches of ≈ 1–4 ms that get
# preempted inflate the median of the longer algorithms; default none).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
venv="${PINENV:-/tmp/pinenv}"
target="${CARGO_TARGET_DIR:-$repo/target}"
calls=100000
if [[ "${1:-}" == "--calls" ]]; then
  calls="$2"
fi

if [[ ! -x "$venv/bin/python3" ]]; then
  python3 -m venv "$venv"
fi
if ! "$venv/bin/python3" -c 'import pinocchio' 2>/dev/null || ! compgen -G "$venv/lib/python3.*/site-packages/cmeel.prefix/include/eigen3" >/dev/null; then
  "$venv/bin/pip" install --quiet pin cmeel-eigen
fi
P="$(echo "$venv"/lib/python3.*/site-packages/cmeel.prefix)"

mkdir -p "$target/pinocchio"
bin="$target/pinocchio/pinocchio_tab34"
if [[ ! -x "$bin" || "$here/pinocchio_tab34.cpp" -nt "$bin" ]]; then
  echo "building $bin" >&2
  g++ -O3 -march=native -DNDEBUG -std=c++17 -DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS \
    -DBOOST_MPL_LIMIT_LIST_SIZE=30 -DBOOST_MPL_LIMIT_VECTOR_SIZE=30 -DBOOST_FUSION_INVOKE_MAX_ARITY=12 \
    "$here/pinocchio_tab34.cpp" -I"$P/include" -I"$P/include/eigen3" -L"$P/lib" -lpinocchio_default \
    -Wl,-rpath,"$P/lib" -o "$bin"
fi

# Build first so that compiling does not overlap either measurement.
(cd "$repo" && cargo build --release -p modrob --bin modrob >&2)
pin_json="$(${RUN_PREFIX:-} "$bin")"
ours_json="$(cd "$repo" && ${RUN_PREFIX:-} cargo run --quiet --release -p modrob --bin modrob -- bench --assembly lwa4p --json --calls "$calls")"

PIN_JSON="$pin_json" OURS_JSON="$ours_json" python3 - <<'EOF'
import json, os
pin = json.loads(os.environ["PIN_JSON"])["ns_per_call"]
ours = json.loads(os.environ["OURS_JSON"])["ns_per_call"]
pairs = [
    ("nea", "rnea"),
    ("mass_matrix", "crba"),
    ("mass_matrix", "crba_local"),
    ("coriolis_matrix", "coriolis_matrix"),
    ("forward_dynamics", "aba"),
]
print(f"{'modrob':<18} {'ns':>8}   {'Pinocchio':<16} {'ns':>8}   ours/Pinocchio")
for o, p in pairs:
    print(f"{o:<18} {ours[o]:>8.1f}   {p:<16} {pin[p]:>8.1f}   {ours[o] / pin[p]:>6.2f}")
print()
for k, v in ours.items():
    if all(k != o for o, _ in pairs):
        print(f"{k:<22} {v:>8.1f} ns")
print(f"\ncontrol_cycle_pb_clik / nea = {ours['control_cycle_pb_clik'] / ours['nea']:.2f}")
EOF
