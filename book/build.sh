#!/usr/bin/env bash
# Builds the book: first the outputs and pictures it shows, made by the project (the robot
# tutorial followed in an empty folder), then mdbook. Needs the release build of the
# workspace (`cargo build --release`) for a quick run; mdbook on the PATH.
set -euo pipefail
cd "$(dirname "$0")"
tutorial/run.sh
mdbook build .
