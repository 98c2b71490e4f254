#!/usr/bin/env bash
# Marcha's one test command: installs what the tests need (system packages included) and runs
# every test of the workspace, the kernel-vcan ones too. `.ci/run` calls exactly this.
#
#   bash tests/run.sh
#
# Needs a Debian-like machine with Rust (rustup). System packages are installed with apt-get
# where missing (through sudo when not root).
set -euo pipefail
cd "$(dirname "$0")/.."

say() { printf '\n== %s\n' "$*"; }

# Packages the tests use: tmux (the scripted pendant session), can-utils (peers on vcan),
# python3-venv (the benchmark and peer scripts). The vcan harness installs its own (QEMU,
# Debian's kernel, busybox) when the host kernel has no CAN: see tests/vcan/README.md.
packages=(tmux can-utils python3-venv)
missing=()
for p in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
done
if ((${#missing[@]})); then
    say "installing ${missing[*]}"
    sudo_cmd=()
    [[ $(id -u) -eq 0 ]] || sudo_cmd=(sudo)
    "${sudo_cmd[@]}" apt-get update -qq
    DEBIAN_FRONTEND=noninteractive "${sudo_cmd[@]}" apt-get install -y -qq "${missing[@]}"
fi

say "cargo test --workspace"
cargo test --workspace --locked

# The tests that need a kernel vcan interface: on the host where its kernel has CAN, else in
# a QEMU guest (tests/vcan/README.md). A missing vcan0 fails these tests; nothing is skipped.
# In one boot: canopen's SocketCAN transport suite and can-utils interplay; `marcha sim` as its
# own process checked with candump (boot-ups, heartbeats, SYNC every 4 ms with the contracted
# PDOs, jitter printed); teach -> record -> learn -> replay through real frames; the simulator
# killed mid-replay; python-canopen against the simulated arm and our driver against Python
# drives. The simulated arm integrates at 500 Hz there (its default is 1 kHz): the
# emulated guest is slow, and 500 Hz is still twice the bus rate.
# The interop test: python-canopen as a third-party master against `marcha sim`, and Python
# CiA 402 drives on its LocalNode under our driver (tests/interop/). Its venv (PyPI, pinned
# versions) is made here on the host; the guest has no network but sees the host's files.
say "python-canopen venv for the interop test"
bash tests/interop/venv.sh
say "kernel vcan: transport suite, can-utils, marcha sim on the bus, teach-learn-replay, fault, bus errors, interop"
# The e2e tests start target/debug/marcha (next to their own binaries; MARCHA_BIN overrides).
cargo build -p marcha --locked
MARCHA_E2E_PHYSICS_RATE=500 tests/vcan/run-tests.sh -p canopen -p e2e --features canopen/vcan,e2e/vcan \
    --test vcan --test bus --test fault --test bus_error --test teach_replay --test interop --locked \
    -- --test-threads=1 --nocapture

# A short run of every fuzz target (frame decoders, the SDO server, the EDS reader; the task
# TOML, demonstration CSV, `.npy` and occupancy PNG readers).
say "fuzzing (short run)"
if ! rustup run nightly rustc --version >/dev/null 2>&1; then
    rustup toolchain install nightly --profile minimal
fi
bash crates/canopen/fuzz/run-short.sh "${MARCHA_FUZZ_SECONDS:-10}"
bash crates/planner/fuzz/run-short.sh "${MARCHA_FUZZ_SECONDS:-10}"

# The simulated drives' EDS files read by an independent CANopen implementation (Python
# `canopen` from PyPI, in a venv under the target directory).
say "EDS cross-check with Python canopen"
bash crates/canopen/tests/eds-pycanopen.sh
