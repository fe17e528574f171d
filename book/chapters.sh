#!/usr/bin/env bash
# Runs the shell commands of the book's other chapters — quick start, concepts, experiments,
# plugins, numerics — in a folder that stands for the repository's root, and copies the
# pictures the book shows into book/src/generated/. (The robot tutorial and the exoskeleton
# chapters have scripts of their own beside this one.) The chapters include their commands
# from this file.
#
# The short mode, the one departure from a reader's run: `cargo` below is a function that runs
# the built mtpilco, where `learn` of a bundled experiment (or of the C tutorial's file) reads it
# cut to one learning iteration, `--repetitions N` runs one repetition, `bench cartpole-targets
# --iterations 8` one iteration with 30 optimizer iterations, and `bench scaling` its three
# smallest sizes once (`--quick --runs 1`). The quick start's command and the concepts chapter's
# pendulum run in full: the book shows their pictures. The quick start's `cargo test` is not
# run here: CI runs it itself (.ci/run).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
gen="$root/book/src/generated"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
mkdir -p "$gen" "$work/short"
bin="$root/target/release/mtpilco"
[[ -x $bin ]] || (cd "$root" && command cargo build --release --quiet)
# The repository's root as the chapters see it, without writing into the checkout.
for entry in plugins tests target; do ln -s "$root/$entry" "$work/$entry"; done
for f in "$root"/plugins/classic/experiments/*.toml "$root"/plugins/c_example/spring-mass.toml; do
  sed 's/^iterations = .*/iterations = 1/' "$f" > "$work/short/$(basename "$f")"
done
short=1

cargo() { # the chapters' cargo commands; `run --release -- ARGS` in the short mode
  if [[ $1 != run || $2 != --release || $3 != -- ]]; then (cd "$root" && command cargo "$@"); return; fi
  shift 3
  local args=()
  while (($#)); do
    if ((short)) && [[ ${args[0]:-} == learn && ${#args[@]} == 1 ]]; then
      local name; name="$(basename "$1" .toml)"
      if [[ -f $work/short/$name.toml ]]; then args+=("$work/short/$name.toml"); shift; continue; fi
    fi
    case "$1" in
      --repetitions) args+=(--repetitions 1); shift 2 ;;
      --iterations) args+=(--iterations 1 --optimizer-iterations 30); shift 2 ;;
      *) args+=("$1"); shift ;;
    esac
  done
  if ((short)) && [[ ${args[0]} == bench && ${args[1]} == scaling ]]; then args+=(--quick --runs 1); fi
  "$bin" "${args[@]}"
}

cd "$work"
# The first-run chapter. The clone is of this checkout, and its cargo commands run in the
# checkout (the `cargo` function above), whose build the clone's would be; `cargo install`
# installs into the scratch folder instead of ~/.cargo.
repository="$root"
export CARGO_INSTALL_ROOT="$work/cargo-home"
export PATH="$CARGO_INSTALL_ROOT/bin:$PATH"
{
# ANCHOR: first-run-check
rustc --version       # 1.89 or newer
cargo --version
git --version
cc --version          # for the chapter on a system in C
# ANCHOR_END: first-run-check
} > /dev/null
# ANCHOR: first-run-build
git clone "$repository" mtpilco
cd mtpilco
cargo build --release
# ANCHOR_END: first-run-build
ln -s "$root/target" target
{
# ANCHOR: first-run-call
cargo run --release -- --version          # build if needed, then run
target/release/mtpilco --version          # the binary itself
cargo install --path . --locked           # mtpilco on the PATH
mtpilco --version
mtpilco --help
mtpilco list
# ANCHOR_END: first-run-call
} > "$work/first-run.txt"
grep '^mtpilco ' "$work/first-run.txt" | head -1 > "$gen/first-run-version.txt"
sed -n '/^plugins:/,$p' "$work/first-run.txt" > "$gen/first-run-list.txt"
sed -n '/^registered components:/,$p' "$work/first-run.txt" > "$gen/registered-components.txt"
# ANCHOR: first-run-doc
cargo doc --release --no-deps --workspace
# ANCHOR_END: first-run-doc
cd "$work"
short=0
# ANCHOR: quick-start
# the paper's "different weights" experiment on the simulated user (about a minute after the build)
cargo run --release -- exo reproduce --scenario weights --out results/weights
# ANCHOR_END: quick-start
cp results/weights/mvc_bars.svg "$gen/weights-mvc_bars.svg"
cp results/weights/plots/multi-task--2.5_kg.svg "$gen/weights-multi-task-2.5kg.svg"
cp results/weights/plots/multi-task--5.0_kg.svg "$gen/weights-multi-task-5kg.svg"
cp results/weights/table.txt "$gen/weights-table.txt"
# ANCHOR: concepts
cargo run --release -- learn pendulum --out runs/pendulum
cargo run --release -- plot runs/pendulum     # runs/pendulum/plots/costs.svg, prediction-*.svg
# ANCHOR_END: concepts
cp runs/pendulum/plots/costs.svg "$gen/pendulum-costs.svg"
cp runs/pendulum/plots/prediction-pendulum.svg "$gen/pendulum-prediction.svg"
# The concepts chapter's table of the same session, from its iterations.jsonl.
python3 - runs/pendulum/iterations.jsonl > "$gen/pendulum-iterations.txt" <<'TABLE'
import json, sys
print("iteration  predicted  real")
for line in open(sys.argv[1]):
    it = json.loads(line)
    print(f"{it['iteration']:>9}  {it['predicted_cost']:>9.1f}  {it['trial_costs'][0]:>4.1f}")
TABLE
short=1
# ANCHOR: experiments
cargo run --release -- learn cartpole --out runs/cp      # a bundled name or a file
cargo run --release -- resume runs/cp                    # after a crash: continues bit for bit
cargo run --release -- evaluate runs/cp --repetitions 5  # real trials of the learned policy
cargo run --release -- plot runs/cp                      # runs/cp/plots/*.svg and *.png
# ANCHOR_END: experiments
{
# ANCHOR: troubleshoot
cargo run --release -- learn cartpole --out runs/why --json     # one JSON line per iteration
cargo run --release -- plot runs/why                            # costs.svg, prediction-<task>.svg
cargo run --release -- evaluate runs/why --out runs/why/evaluation   # where every trial ends
tail -n 1 runs/why/iterations.jsonl                             # the last iteration, as kept
# ANCHOR_END: troubleshoot
} > "$work/troubleshoot.txt"
grep '^{"iteration"' "$work/troubleshoot.txt" | head -1 > "$gen/troubleshoot-learn.txt"
sed -n '/^task /,/^mean real cost/p' "$work/troubleshoot.txt" > "$gen/troubleshoot-evaluate.txt"
# ANCHOR: pendulum
cargo run --release -- learn pendulum --out runs/p
cargo run --release -- plot runs/p
# ANCHOR_END: pendulum
# ANCHOR: targets
cargo run --release -- learn cartpole-targets --out runs/targets
cargo run --release -- evaluate runs/targets --eta 0.25 --repetitions 5   # an unseen target
# the multi-target policy against one policy per test target, trained alone on it
cargo run --release -- bench cartpole-targets --train=-0.5,0,0.5 --test=-0.25,0.25 --iterations 8
# ANCHOR_END: targets
# ANCHOR: dynamic
cargo build --release -p mtpilco-dynamic-example
cargo run --release -- list --load target/release/libmtpilco_dynamic_example.so
# ANCHOR_END: dynamic
# ANCHOR: c-build
cc -shared -fPIC -O2 -o libspring_mass.so plugins/c_example/spring_mass.c
cargo run --release -- list --load ./libspring_mass.so
# ANCHOR_END: c-build
# ANCHOR: c-learn
cargo run --release -- learn plugins/c_example/spring-mass.toml --out runs/spring-mass
cargo run --release -- plot runs/spring-mass
# ANCHOR_END: c-learn
{
# ANCHOR: components
cargo run --release --example custom_optimizer
# ANCHOR_END: components
} > "$gen/custom-optimizer.txt"
{
# ANCHOR: custom-model
cargo run --release --example custom_model
# ANCHOR_END: custom-model
} > "$gen/custom-model.txt"
# ANCHOR: bench
cargo run --release -- bench objective tests/golden/value.json          # J + dJ/dθ, one task
cargo run --release -- bench objective tests/golden/value_multitask.json # two tasks
cargo run --release --example bench_pieces                              # the pieces, and GP training
cargo run --release -- bench scaling tests/golden/value.json            # the table below (about 2 minutes)
# ANCHOR_END: bench
