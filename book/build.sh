#!/usr/bin/env bash
# Builds the book with the pictures and outputs it shows made by the project itself, then
# mdbook: the robot tutorial followed in an empty folder (book/tutorial/run.sh), the
# exoskeleton chapters' commands in their short mode (book/exoskeleton/run.sh), the pendulum
# session of the concepts chapter, and the main command's weights run of the quick start.
# About four minutes after the release build (`cargo build --release`); mdbook on the PATH.
set -euo pipefail
book="$(cd "$(dirname "$0")" && pwd)"
gen="$book/src/generated"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
mkdir -p "$gen"
"$book/tutorial/run.sh"
"$book/exoskeleton/run.sh"
cd "$book/.."
mtpilco() { cargo run --release --quiet -- "$@"; }
# Concepts: a pendulum session's prediction against its last trial, and its cost per iteration.
mtpilco learn pendulum --out "$work/pendulum" --quiet
mtpilco plot "$work/pendulum" > /dev/null
cp "$work/pendulum/plots/costs.svg" "$gen/pendulum-costs.svg"
cp "$work/pendulum/plots/prediction-pendulum.svg" "$gen/pendulum-prediction.svg"
# Quick start: the README's main command, the paper's Fig. 5 as bars and one strategy's trials.
mtpilco exo reproduce --scenario weights --out "$work/weights" --quiet
cp "$work/weights/mvc_bars.svg" "$gen/weights-mvc_bars.svg"
cp "$work/weights/plots/multi-task--2.5_kg.svg" "$gen/weights-multi-task-2.5kg.svg"
# Warning-free: a missing include or a broken summary entry is a warning mdbook builds past.
mdbook build "$book" 2>&1 | tee "$work/mdbook.log"
if grep -q "WARN\|ERROR" "$work/mdbook.log"; then echo "mdbook warned (above)" >&2; exit 1; fi
# Every internal link and picture of the built pages resolves.
python3 "$book/check_links.py" "$book/book"
