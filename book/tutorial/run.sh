#!/usr/bin/env bash
# Follows the book's robot tutorial (book/src/tutorial.md) in a fresh folder, command by
# command, and keeps what each printed in book/src/tutorial-output/ (the chapter includes it).
# Two departures from a reader's session, both about this machine rather than the steps: the
# clone is at this checkout instead of ../mtpilco, and the build reuses the checkout's target
# folder (CARGO_TARGET_DIR) instead of building every dependency again.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
out="$root/book/src/tutorial-output"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
mkdir -p "$out"
export CARGO_TARGET_DIR="$root/target"

cd "$work"
# ANCHOR: new
cargo new carriage
cd carriage
# ANCHOR_END: new
sed "s#path = \"../mtpilco\"#path = \"$root\"#" "$root/book/tutorial/carriage/Cargo.toml" > Cargo.toml
cp "$root/book/tutorial/carriage/src/main.rs" src/main.rs
cp "$root/book/tutorial/carriage/carriage.toml" carriage.toml
# The reader copies ../mtpilco/Cargo.lock (the versions mtpilco is tested with).
cp "$root/Cargo.lock" .
run() { # the command, its output kept as $1.txt
  local name="$1"; shift
  echo "\$ $*" > "$out/$name.txt"
  "$@" | tee -a "$out/$name.txt"
}
cargo build --release
run list cargo run --release --quiet -- list
run learn cargo run --release --quiet -- learn carriage.toml --out session
run plot cargo run --release --quiet -- plot session
run evaluate-train cargo run --release --quiet -- evaluate session --task 1 --repetitions 3
run evaluate cargo run --release --quiet -- evaluate session --task 0 --eta 1.5 --repetitions 3
run evaluate-heavy cargo run --release --quiet -- evaluate session --task 0 --eta 3 --repetitions 3
cp session/plots/*.svg session/plots/*.png "$out/"
