#!/usr/bin/env bash
# Follows the book's robot tutorial (book/src/tutorial.md) in a fresh folder, command by
# command, and keeps what each printed in book/src/tutorial-output/ (the chapter includes it).
# Departures from a reader's session, about this machine rather than the steps: the clone is at
# this checkout instead of ../mtpilco, the build reuses the checkout's target folder
# (CARGO_TARGET_DIR) instead of building every dependency again, and on the rig the operator's
# Enter before each trial comes from `yes`.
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
cp "$root"/book/tutorial/carriage/src/{rig,scaling,cost}.rs src/
cp "$root/book/tutorial/carriage/carriage.toml" "$root/book/tutorial/carriage/carriage-rig.toml" .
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
# Seeds 1-6 of a config: the chapter's tables of where each session's policy ends, on a
# training load, between the training loads and beyond them.
seed_table() { # config, table
  local stem; stem="$(basename "$1" .toml)"
  for seed in 1 2 3 4 5 6; do
    sed "s/^seed = .*/seed = $seed/" "$1" > "$stem-$seed.toml"
    cargo run --release --quiet -- learn "$stem-$seed.toml" --out "$stem-$seed" --quiet
    for eta in 2 1.5 3; do
      cargo run --release --quiet -- evaluate "$stem-$seed" --eta "$eta" --repetitions 3 --json > "$stem-$seed/eval-$eta.json"
    done
  done
  python3 - "$stem" > "$out/$2" <<'TABLE'
import json, sys
stem = sys.argv[1]
print(f"{'seed':>4}  {'last iteration':>14}  " + "  ".join(f"{f'{e} kg: cost, final x':>26}" for e in ("2", "1.5", "3")))
for seed in range(1, 7):
    last = [json.loads(l) for l in open(f"{stem}-{seed}/iterations.jsonl")][-1]
    row = f"{seed:>4}  {sum(last['trial_costs']) / len(last['trial_costs']):>14.2f}"
    for eta in ("2", "1.5", "3"):
        e = json.load(open(f"{stem}-{seed}/eval-{eta}.json"))
        xs = [x[0] for x in e["final_states"]]
        row += f"  {e['mean_cost']:>8.2f}, {min(xs):+.2f} to {max(xs):+.2f} m"
    print(row)
TABLE
}
seed_table carriage.toml seeds.txt
# The chapter's cost and parametrization of the carriage's own.
cp "$root/book/tutorial/carriage/carriage-arrival.toml" "$root/book/tutorial/carriage/carriage-load-scaling.toml" .
run learn-arrival cargo run --release --quiet -- learn carriage-arrival.toml --out arrival
run evaluate-arrival cargo run --release --quiet -- evaluate arrival --task 0 --eta 1.5 --repetitions 3
seed_table carriage-arrival.toml seeds-arrival.txt
run learn-load-scaling cargo run --release --quiet -- learn carriage-load-scaling.toml --out scaled
run evaluate-load-scaling cargo run --release --quiet -- evaluate scaled --task 0 --eta 3 --repetitions 3
seed_table carriage-load-scaling.toml seeds-load-scaling.txt
# The chapter on your own robot on hardware: the carriage on its (simulated) rig in real time.
# The operator's Enter before each trial is pressed by `yes`.
at_the_rig() { # as run, with the operator's Enter for every trial
  local name="$1"; shift
  echo "\$ $*" > "$out/$name.txt"
  { yes "" || true; } | "$@" | tee -a "$out/$name.txt"
}
run tests cargo test --release --quiet
at_the_rig rig-learn cargo run --release --quiet -- learn carriage-rig.toml --out rig-session
at_the_rig rig-resume cargo run --release --quiet -- resume rig-session
at_the_rig rig-evaluate cargo run --release --quiet -- evaluate rig-session --task 1 --repetitions 3 --out rig-evaluation
ls rig-session/trials > "$out/rig-trials.txt"
