#!/usr/bin/env bash
# Runs every command of the book's exoskeleton chapters (book/src/exoskeleton.md and
# hardware.md) in a fresh folder, in a short mode, and keeps what each printed in
# book/src/exoskeleton-output/ (the chapters include the commands from this file and show the
# outputs).
#
# The short mode, the one departure from a reader's run (a full run takes an hour): the
# commands are the chapters' own, but `cargo` below is a function that runs the built mtpilco
# with three substitutions — `--scenario weights|trajectories` (but for `exo validate`, whose
# figures are the simulated user's) reads a copy of the bundled scenario cut to one session per method, two initial and two learning trials, 20 basis
# functions, a small optimizer budget and two test repetitions; `--seeds 10` runs two seeds,
# `--trials 5` two trials, `--seconds 600` five seconds; `exo frontier` searches three pressure
# levels in one sweep. And the emulator's
# pseudo-terminal is whatever path it printed, not the chapter's /dev/pts/3.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
out="$root/book/src/exoskeleton-output"
work="$(mktemp -d)"
emulator=""
stop_emulator() { [[ -z $emulator ]] || { pkill -P "$emulator" 2>/dev/null; kill "$emulator" 2>/dev/null; } || true; }
trap 'stop_emulator; rm -rf "$work"' EXIT
mkdir -p "$out"
bin="$root/target/release/mtpilco"
[[ -x $bin ]] || (cd "$root" && command cargo build --release --quiet)

for scenario in weights trajectories; do
  sed -e 's/^sessions = .*/sessions = 1/' -e 's/^initial_trials = .*/initial_trials = 2/' \
    -e 's/^learning_trials = .*/learning_trials = 2/' -e 's/^basis_functions = .*/basis_functions = 20/' \
    -e 's/^familiarization_trials = .*/familiarization_trials = 2/' -e 's/^test_repetitions = .*/test_repetitions = 2/' \
    -e 's/^max_iters = .*/max_iters = 20/' -e 's/^max_evaluations = .*/max_evaluations = 30/' \
    "$root/exo_elbow/scenarios/$scenario.toml" > "$work/$scenario-short.toml"
done
pty=""
fw_pty=""

cargo() { # `cargo run --release -- ARGS`, as the chapters write it, in the short mode
  [[ $1 == run && $2 == --release && $3 == -- ]] || { echo "not a chapter command: cargo $*" >&2; return 1; }
  shift 3
  local args=()
  while (($#)); do
    case "$1" in
      --scenario) [[ ${args[1]} == validate ]] && args+=("$1" "$2") || args+=(--config "$work/$2-short.toml"); shift 2 ;;
      --seeds) args+=(--seeds 2); shift 2 ;;
      --seconds) args+=(--seconds 5); shift 2 ;;
      --trials) args+=(--trials 2); shift 2 ;;
      /dev/pts/3) args+=("$pty"); shift ;;
      /dev/pts/4) args+=("$fw_pty"); shift ;;
      *) args+=("$1"); shift ;;
    esac
  done
  if [[ ${args[0]} == exo && ${args[1]} == frontier ]]; then args+=(--levels 3 --sweeps 1); fi
  "$bin" "${args[@]}"
}

cd "$work"
# ANCHOR: reproduce
cargo run --release -- exo reproduce --scenario weights --out results/weights
cargo run --release -- exo reproduce --scenario trajectories --out results/trajectories
# ANCHOR_END: reproduce
cp results/weights/table.txt "$out/weights-table.txt"
# ANCHOR: seeds
cargo run --release -- exo reproduce --scenario weights --seeds 10 --out results/weights-10
# ANCHOR_END: seeds
cp results/weights-10/summary.txt "$out/weights-summary.txt"
{
# ANCHOR: evaluate
cargo run --release -- exo evaluate results/weights --method multi-task --eta 1.6 --load 4 --user weak
# ANCHOR_END: evaluate
} | tee "$out/evaluate.txt"
# ANCHOR: session
cargo run --release -- exo learn --scenario weights --method multi-task --out s1
# killed? continue where the checkpoint left it:
cargo run --release -- exo resume s1
cargo run --release -- plot s1      # cost per iteration, prediction ± 2σ against the last trial
# ANCHOR_END: session
ls s1 > "$out/session-files.txt"
{
# ANCHOR: frontier
cargo run --release -- exo frontier results/weights
# ANCHOR_END: frontier
} | tee "$out/frontier.txt"
{
# ANCHOR: validate
cargo run --release -- exo validate --scenario weights
# ANCHOR_END: validate
} | tee "$out/validate.txt"

# The hardware chapter, against the emulator. The emulator serves until killed; the next
# commands wait for the path it prints.
{
# ANCHOR: emulate
cargo run --release -- exo emulate --link pty
# ANCHOR_END: emulate
} > "$work/emulator.txt" 2> "$work/emulator.log" &
emulator=$!
for _ in $(seq 100); do
  pty="$(grep -o '/dev/pts/[0-9]*' "$work/emulator.txt" | head -1 || true)"
  [[ -n $pty ]] && break
  sleep 0.1
done
[[ -n $pty ]] || { echo "the emulator printed no pseudo-terminal" >&2; cat "$work/emulator.log" >&2; exit 1; }
{
# ANCHOR: selftest
cargo run --release -- exo selftest --device /dev/pts/3
# ANCHOR_END: selftest
} | tee "$out/selftest.txt"
cp "$root/book/listings/no-assistance.strategy.json" .
# ANCHOR: familiarization
cargo run --release -- exo run --device /dev/pts/3 no-assistance.strategy.json --eta 1 --load 2.5 --trials 3 --out lab/practice
# ANCHOR_END: familiarization
ls lab/practice > "$out/practice-files.txt"
# ANCHOR: device-learn
cargo run --release -- exo learn --device /dev/pts/3 --scenario weights --method "single-task 2.5 kg" --out lab/s1
# ANCHOR_END: device-learn
ls lab/s1 > "$out/lab-session-files.txt"
# ANCHOR: device-resume
cargo run --release -- exo resume --device /dev/pts/3 lab/s1
# ANCHOR_END: device-resume
{
# ANCHOR: device-run
cargo run --release -- exo run --device /dev/pts/3 lab/s1/strategy.json --eta 1.2 --load 3.0 --trials 5 --out lab/run
cargo run --release -- exo timing --device /dev/pts/3 --seconds 600 --out lab/timing
# ANCHOR_END: device-run
} | tee "$work/device-run.txt"
# exo timing's report: from the last "(ms)" header (exo run prints its own before it).
awk '/^\(ms\)/ { report = "" } { report = report $0 "\n" } END { printf "%s", report }' "$work/device-run.txt" > "$out/timing.txt"
# ANCHOR: display
cargo run --release -- exo run --device /dev/pts/3 lab/s1/strategy.json --eta 1.2 --load 3.0 --trials 5 --out lab/console --display
# ANCHOR_END: display
cp "$root/book/listings/device-config.toml" device.toml
{
# ANCHOR: device-config
cargo run --release -- exo selftest --device /dev/pts/3 --device-config device.toml
# ANCHOR_END: device-config
} | tee "$out/selftest-device-config.txt"
{
# ANCHOR: conformance
cargo run --release -- exo conformance --device /dev/pts/3
# ANCHOR_END: conformance
} | tee "$out/conformance.txt"
{
# ANCHOR: conformance-in-process
cargo run --release -- exo conformance --device in-process
# ANCHOR_END: conformance-in-process
} | tee "$out/conformance-in-process.txt"

# The C firmware skeleton, from a copy of its folder laid out as in the repository. Its
# operator's hands are a pipe: each instruction the suite gives is answered with the command
# that brings the cause about.
mkdir -p exo_elbow && cp -r "$root/exo_elbow/firmware" exo_elbow/
{
# ANCHOR: firmware-build
cc -std=c99 -O2 -Wall -Wextra -o test-fw exo_elbow/firmware/exo_fw.c exo_elbow/firmware/test_fw.c
./test-fw
cc -std=c99 -O2 -Wall -Wextra -o exo-fw-pc exo_elbow/firmware/exo_fw.c exo_elbow/firmware/pc_board.c -lm
# ANCHOR_END: firmware-build
} | tee "$out/firmware-tests.txt"
mkfifo hands
sleep 600 > hands &
holder=$!
./exo-fw-pc < hands > firmware.txt 2> firmware.log &
firmware=$!
for _ in $(seq 100); do
  fw_pty="$(grep -o '/dev/pts/[0-9]*' firmware.txt | head -1 || true)"
  [[ -n $fw_pty ]] && break
  sleep 0.1
done
[[ -n $fw_pty ]] || { echo "the firmware printed no pseudo-terminal" >&2; cat firmware.log >&2; exit 1; }
operator() { # the operator at the firmware's terminal
  while IFS= read -r line; do
    case "$line" in
      "operator: press the E-stop"*) echo "estop on" ;;
      "operator: release the E-stop"*) echo "estop off" ;;
      "operator: raise the muscle's pressure"*) echo "overpressure on" ;;
      "operator: bring the pressure back"*) echo "overpressure off" ;;
      "operator: unplug the joint encoder"*) echo "encoder on" ;;
      "operator: plug the joint encoder"*) echo "encoder off" ;;
      "operator: close the supply valve"*) echo "supply off" ;;
      "operator: open the supply valve"*) echo "supply on" ;;
      "operator: reset the device"*) echo "reset" ;;
      "operator: move the forearm"*) echo "lift on" ;;
      "operator: bring the forearm back"*) echo "lift off" ;;
      "operator: "*) echo "an instruction the plant cannot carry out: $line" >&2; exit 1 ;;
    esac
  done > hands
}
{
# ANCHOR: firmware-conformance
cargo run --release -- exo conformance --device /dev/pts/4 --operator
# ANCHOR_END: firmware-conformance
} 2> >(operator) | tee "$out/firmware-conformance.txt"
kill "$firmware" "$holder" 2>/dev/null || true

# The sweeps chapter: a plan and its batch scripts (nothing submitted). Paths below the
# scratch folder are shown as the chapter's /home/lab.
cp "$root/book/listings/sweep.toml" sweep.toml
{
# ANCHOR: sweep-plan
cargo run --release -- sweep plan sweep.toml --out study
# ANCHOR_END: sweep-plan
} | sed "s|$work|/home/lab|g" | tee "$out/sweep-plan.txt"
{
# ANCHOR: sweep-dry-run
cargo run --release -- sweep run study --slurm --partition short --time 02:00:00 --cpus-per-task 2 --max-parallel 40 --dry-run
# ANCHOR_END: sweep-dry-run
} | sed -e "s|$work|/home/lab|g" -e "s|$bin|/home/lab/mtpilco/target/release/mtpilco|g" | tee "$out/sweep-dry-run.txt"
head -3 study/sweep.json | sed -e "s|$work|/home/lab|g" -e "s|$bin|/home/lab/mtpilco/target/release/mtpilco|g" | cut -c1-400 > "$out/sweep-json-head.txt"
